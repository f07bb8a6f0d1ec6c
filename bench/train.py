"""Training throughput of the three nets, and a coord-loss comparison.

``python bench/train.py``: images per second of a full training step
(forward, L1 loss, backward, Adam step) of each net (coord, mdcn, mtdcn) at the
paper size (256 x 256, base 64, 8 downs) and the cpu-small size (64 x 64,
base 16, 6 downs), on CPU and on CUDA when present, and the epoch time that
implies for the paper's dataset (about 35,000 training models: 8 input views
each for the coord net, one 8-view set each for MDCN / MTDCN). The last line
is ``ratio=<paper-size / cpu-small images per second of the coord net on CPU>``.

``python bench/train.py --stage2 BEFORE AFTER``: seconds per MDCN training step of the demo
(cpu-small, mask head, 4 sets of 8 views, read from the folder's shards and encoded as
:func:`recon.train.loop.train` does) on two stage-2 folders, e.g. of ground truth made by two
rules, alternating ``--repeat`` times; the last line is ``ratio=<AFTER / BEFORE>`` of the
median step times.

``python bench/train.py --layouts``: seconds per cpu-small training step of each net with NCHW or
channels-last weights and with Adam's per-parameter loop or its fused update (what
``recon.train`` uses: channels-last and fused), alternating ``--repeat`` times; the last line is
``ratio=<channels-last + fused / NCHW + loop>`` of MDCN.

``python bench/train.py --compare-coord-loss``: trains the cpu-small coord net
with the ``masked`` and the ``plain`` loss on the same synthetic scenes
(ray-cast ellipsoids, the project's camera) and prints the masked L1 of each
on held-out scenes.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from recon.nets import NET_KINDS, NET_SIZES, build_net, count_parameters  # noqa: E402

PAPER_MODELS = 35_000
INPUT_VIEWS = 8
SIZES = {"paper": 256, "cpu-small": 64}


def _batch(kind: str, b: int, res: int, device) -> tuple[torch.Tensor, torch.Tensor]:
    c = NET_KINDS[kind][0]
    shape = (b, c, res, res) if kind == "coord" else (b, 8, c, res, res)
    return torch.rand(shape, device=device) * 2 - 1, torch.rand(shape, device=device) - 0.5


def step_rate(kind: str, size: str, batch: int, steps: int, device: str, amp: bool = False) -> dict:
    """Median seconds per training step over ``steps`` timed steps (after one
    warm-up step), and images / items (images or 8-view sets) per second."""
    torch.manual_seed(0)
    spec = NET_SIZES[size]
    net = build_net(kind, **spec).to(device).train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4, betas=(0.5, 0.999))
    x, y = _batch(kind, batch, SIZES[size], device)

    def one():
        with torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=amp):
            out = net(x)
        loss = (out.float() - y).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def sync():
        if device == "cuda":
            torch.cuda.synchronize()

    one()
    sync()
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        one()
        sync()
        times.append(time.perf_counter() - t)
    dt = float(np.median(times))  # the median step: robust to other load on a shared machine
    images = batch * (1 if kind == "coord" else 8)
    return {"kind": kind, "size": size, "params": count_parameters(net), "batch": batch,
            "s_per_step": dt, "images_per_s": images / dt, "items_per_s": batch / dt}


def throughput(devices: list[str], steps_paper: int, steps_small: int, amp: bool) -> float:
    ratio = None
    for device in devices:
        for size in ("paper", "cpu-small"):
            for kind in ("coord", "mdcn", "mtdcn"):
                if device == "cpu":
                    batch = {"paper": 2 if kind == "coord" else 1, "cpu-small": 16 if kind == "coord" else 2}[size]
                else:
                    batch = {"paper": 16 if kind == "coord" else 4, "cpu-small": 64 if kind == "coord" else 16}[size]
                steps = steps_paper if size == "paper" else steps_small
                r = step_rate(kind, size, batch, steps, device, amp and device == "cuda")
                items = PAPER_MODELS * INPUT_VIEWS if kind == "coord" else PAPER_MODELS
                epoch_h = items / r["items_per_s"] / 3600
                unit = "images" if kind == "coord" else "8-view sets"
                print(f"{device:4s} {size:9s} {SIZES[size]:3d}px {kind:5s} params {r['params'] / 1e6:6.2f}M "
                      f"batch {batch:3d} ({unit}): {r['s_per_step']:7.3f} s/step, "
                      f"{r['images_per_s']:8.2f} images/s -> one epoch of {items} {unit}: {epoch_h:8.2f} h",
                      flush=True)
                if kind == "coord":
                    if size == "paper":
                        paper_ips = r["images_per_s"]
                    elif ratio is None:
                        ratio = paper_ips / r["images_per_s"]
    print("(epoch times are for the paper's training set: 35,000 models; x 8 input views for the coord net)")
    print("ratio = images/s of the paper-size coord net (256 px) / images/s of the cpu-small coord net "
          f"(64 px), on {devices[0]}")
    print(f"ratio={ratio:.5f}")
    return ratio


# --- coord-loss comparison on synthetic scenes ------------------------------------------------

def synthetic_coord_items(n: int, res: int, seed: int) -> list[dict]:
    """``n`` ray-cast views of random textured ellipsoids (object frame, bbox
    diagonal <= 1), seen from random cameras at distance 2 with the project's
    intrinsics: items ``{"rgb" (3,H,W) in [-1,1], "coord" (3,H,W) raw xyz, "mask" (H,W)}``."""
    from common.camera import intrinsics, look_at, pixel_rays, random_view_positions

    rng = np.random.default_rng(seed)
    K = intrinsics(res)
    eyes = random_view_positions(n, seed=seed)
    items = []
    for i in range(n):
        radii = rng.uniform(0.12, 0.35, 3)
        radii *= min(1.0, 0.5 / np.linalg.norm(radii))
        color = rng.uniform(0.2, 1.0, 3)
        origin, d = pixel_rays(look_at(eyes[i]), K, res, res)  # object-frame rays through the pixel centres
        o, dd = origin / radii, d / radii
        a = (dd * dd).sum(1)
        b = 2 * (dd @ o)
        c = o @ o - 1
        disc = b * b - 4 * a * c
        hit = disc > 0
        s = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0)
        p = origin + s[:, None] * d
        nrm = p / radii**2
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
        light = np.array([0.3, -0.8, -0.5]) / np.linalg.norm([0.3, -0.8, -0.5])
        shade = 0.35 + 0.65 * np.clip(nrm @ light, 0, 1)
        stripes = 0.75 + 0.25 * np.sign(np.sin(p[:, 1] * 25))
        rgb = np.where(hit[:, None], color * (shade * stripes)[:, None], 0.0) * 2 - 1
        coord = np.where(hit[:, None], p, 0.0)
        items.append({"rgb": torch.from_numpy(rgb.reshape(res, res, 3).transpose(2, 0, 1).astype(np.float32)),
                      "coord": torch.from_numpy(coord.reshape(res, res, 3).transpose(2, 0, 1).astype(np.float32)),
                      "mask": torch.from_numpy(hit.reshape(res, res))})
    return items


class _Items(torch.utils.data.Dataset):
    def __init__(self, items):
        self.items = items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def compare_coord_loss(n_train: int, n_test: int, res: int, epochs: int, seeds: list[int]) -> None:
    from recon.train.config import TrainConfig
    from recon.train.loop import train

    data = {"train": _Items(synthetic_coord_items(n_train, res, 1)),
            "test": _Items(synthetic_coord_items(n_test, res, 2))}
    results = {}
    for loss in ("masked", "plain"):
        for seed in seeds:
            with tempfile.TemporaryDirectory() as tmp:
                t = time.perf_counter()
                r = train("coord", data, Path(tmp) / "run",
                          TrainConfig(preset="cpu-small", epochs=epochs, decay_epochs=epochs // 2, seed=seed,
                                      coord_loss=loss, quiet=True, device="cpu"))
            results.setdefault(loss, []).append(r["test_masked_l1"])
            print(f"coord loss {loss:6s} seed {seed}: test masked L1 {r['test_masked_l1']:.5f} "
                  f"(train loss {r['train_loss']:.5f}, {r['step']} steps, {time.perf_counter() - t:.0f} s)",
                  flush=True)
    for loss, v in results.items():
        print(f"{loss:6s}: mean test masked L1 over {len(v)} seeds = {np.mean(v):.5f}")


def stage2_steps(folders: list[str], steps: int, repeat: int, kind: str = "mdcn") -> float:
    """Median seconds per training step on each stage-2 folder (the demo's settings); AFTER / BEFORE."""
    from recon.train.config import TrainConfig
    from recon.train.loop import train

    per: dict[str, list[float]] = {f: [] for f in folders}
    for r in range(repeat):
        for f in folders:
            with tempfile.TemporaryDirectory() as tmp:
                cfg = TrainConfig(preset="cpu-small", epochs=1, batch_size=4, mask_head=True, max_steps=steps,
                                  evaluate=False, quiet=True, device="cpu")
                train(kind, f, Path(tmp) / "warm", dataclasses.replace(cfg, max_steps=2))
                t = time.perf_counter()
                out = train(kind, f, Path(tmp) / "run", cfg)
                per[f].append((time.perf_counter() - t) / out["step"])
            print(f"{kind} repeat {r + 1}: {f}: {per[f][-1] * 1000:.1f} ms/step", flush=True)
    med = [float(np.median(per[f])) for f in folders]
    for f, m in zip(folders, med):
        print(f"{kind} {f}: median {m * 1000:.1f} ms per step of 4 sets of 8 views")
    print(f"ratio={med[-1] / med[0]:.4f}")
    return med[-1] / med[0]


def layouts(kinds: list[str], steps: int, repeat: int) -> float:
    """Median seconds per cpu-small training step (batches of the demo: 16 coord images, 4 sets of
    8 views) of each kind in four set-ups, alternating ``repeat`` times: NCHW or channels-last
    weights, Adam's per-parameter loop or its fused update. The last line is
    ``ratio=<channels-last + fused / NCHW + loop>`` of the last kind (recon.train's set-up against
    the one before it)."""
    setups = {"nchw+loop": (False, None), "nchw+fused": (False, True), "channels_last+loop": (True, None),
              "channels_last+fused": (True, True)}
    ratio = float("nan")
    for kind in kinds:
        runs = {}
        for name, (cl, fused) in setups.items():
            torch.manual_seed(0)
            net = build_net(kind, **NET_SIZES["cpu-small"], **({} if kind == "coord" else {"mask_head": True}))
            net = net.to(memory_format=torch.channels_last) if cl else net
            opt = torch.optim.Adam(net.parameters(), lr=1e-4, betas=(0.5, 0.999), fused=fused)
            x, y = _batch(kind, 16 if kind == "coord" else 4, SIZES["cpu-small"], "cpu")
            runs[name] = (net, opt, x, y if kind == "coord" else torch.cat([y, y[:, :, :1]], 2))
        per: dict[str, list[float]] = {n: [] for n in setups}
        for _ in range(repeat):
            for name, (net, opt, x, y) in runs.items():
                t = time.perf_counter()
                for _ in range(steps):
                    loss = (net(x) - y).abs().mean()
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                per[name].append((time.perf_counter() - t) / steps)
        med = {n: float(np.median(v)) for n, v in per.items()}
        for n, m in med.items():
            print(f"{kind} {n}: median {m * 1000:.1f} ms per step ({m / med['nchw+loop']:.3f} of nchw+loop)")
        ratio = med["channels_last+fused"] / med["nchw+loop"]
    print(f"ratio={ratio:.4f}")
    return ratio


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto",
                   help="auto: CPU, then CUDA when available")
    p.add_argument("--steps-paper", type=int, default=2, help="timed steps at the paper size")
    p.add_argument("--steps-small", type=int, default=6, help="timed steps at the cpu-small size")
    p.add_argument("--amp", action="store_true", help="bfloat16 autocast on CUDA")
    p.add_argument("--compare-coord-loss", action="store_true", help="masked vs plain coord loss instead")
    p.add_argument("--stage2", nargs=2, metavar=("BEFORE", "AFTER"),
                   help="seconds per MDCN training step on two stage-2 folders instead")
    p.add_argument("--repeat", type=int, default=3, help="--stage2: alternations")
    p.add_argument("--stage2-steps", type=int, default=40, help="--stage2: timed steps per run")
    p.add_argument("--layouts", action="store_true",
                   help="seconds per cpu-small step: NCHW / channels-last weights x loop / fused Adam")
    p.add_argument("--n-train", type=int, default=256)
    p.add_argument("--n-test", type=int, default=64)
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads (0: torch's default). On a loaded machine 1 can be much faster")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.stage2:
        stage2_steps(args.stage2, args.stage2_steps, args.repeat)
        return 0
    if args.layouts:
        layouts(["coord", "mtdcn", "mdcn"], args.steps_small, args.repeat)
        return 0
    if args.compare_coord_loss:
        compare_coord_loss(args.n_train, args.n_test, 64, args.epochs, args.seeds)
        return 0
    devices = {"auto": ["cpu"] + (["cuda"] if torch.cuda.is_available() else []),
               "cpu": ["cpu"], "cuda": ["cuda"]}[args.device]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads"
          + (f", {torch.cuda.get_device_name()}" if torch.cuda.is_available() else ""))
    throughput(devices, args.steps_paper, args.steps_small, args.amp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
