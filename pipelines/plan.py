"""The plan of ``python -m pipelines paper --dry-run``: the datasets with their model counts from the
real source listings, the sizes on disk and the time of every step on this machine, extrapolated
from measuring a few renders and training steps (:func:`make_plan`, :func:`format_plan`)."""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from common import format as fmt

from .comparison import PIX3D_NOTE
from .paper import TINY_NET, PaperConfig, epochs_of, make_steps
from .steps import Step
from .task import Build, Measured, resolve_device


def _refs_to_measure(refs, n: int):
    """Up to ``n`` refs from different categories first (the first ref of each), then the rest."""
    firsts, rest, seen = [], [], set()
    for r in refs:
        (rest if r.category in seen else firsts).append(r)
        seen.add(r.category)
    return (firsts + rest)[: max(n * 3, n)]


def measure_render(refs, render: dict, build_seed: int, n: int = 2) -> dict:
    """Render ``n`` models of ``refs`` with ``render`` settings; time them and measure their shard bytes.

    Returns ``seconds_per_model``, ``bytes_per_model`` (gzip shard as the build writes),
    ``stage2_bytes_per_row`` (a shard of the ground-truth views twice, as a stage-2 row holds),
    ``keys`` (the models rendered), ``failures`` and ``row`` (the first rendered row, for the
    fusion and metric timings).
    """
    from datagen import shards
    from datagen.build import empty_shapes, render_rows
    from datagen.render import RenderConfig

    cfg = RenderConfig.from_dict(render)
    done, failures, seconds = [], [], 0.0
    for ref in _refs_to_measure(refs, n):
        if len(done) >= n:
            break
        t = time.perf_counter()
        rows, kept, fail, _ = render_rows([ref], cfg, build_seed)
        dt = time.perf_counter() - t
        failures += fail
        if rows:
            seconds += dt
            done.append((ref, rows[0]))
    if not done:
        raise RuntimeError(f"no model of the source could be rendered for the measurement: {failures[:3]}")
    with tempfile.TemporaryDirectory() as tmp:
        cols = shards.stack_rows([r for _, r in done], [f.key for f, _ in done], [f.category for f, _ in done],
                                 [f.split for f, _ in done], empty_shapes(cfg))
        info = shards.write_shard(Path(tmp) / shards.shard_name(0), cols)
        s2 = {"key": cols["key"], "category": cols["category"], "split": cols["split"],
              "part_depth": cols["view_depth"], "part_texture": cols["view_texture"],
              "view_depth": cols["view_depth"], "view_texture": cols["view_texture"]}
        info2 = shards.write_shard(Path(tmp) / shards.shard_name(1), s2)
    return {"seconds_per_model": seconds / len(done), "bytes_per_model": info["bytes"] / len(done),
            "stage2_bytes_per_row": info2["bytes"] / len(done), "keys": [f.key for f, _ in done],
            "failures": [list(f) for f in failures], "row": done[0][1]}


def measure_nets(size: dict, resolution: int, device: str = "cpu", steps: int = 2, batch: dict | None = None) -> dict:
    """Time training steps and forward passes of the three nets at ``size`` and ``resolution``.

    A training step is forward, L1 loss against a random target, backward and an Adam
    step, on a batch of ``batch[kind]`` items (coord: images; mdcn / mtdcn: sets of
    8 views); one warm-up step, then the mean of ``steps``.

    Returns ``{kind: {"train_seconds_per_item", "forward_seconds_per_item", "parameters",
    "batch"}}``.
    """
    import torch

    from recon.nets import build_net, count_parameters

    batch = batch or {"coord": 2, "mdcn": 1, "mtdcn": 1}
    dev = torch.device(device)
    out = {}

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize()

    for kind in ("coord", "mdcn", "mtdcn"):
        b = int(batch[kind])
        net = build_net(kind, **size).to(dev)
        opt = torch.optim.Adam(net.parameters(), lr=1e-4, betas=(0.5, 0.999))
        shape = (b, 3, resolution, resolution) if kind == "coord" else \
            (b, 8, 1 if kind == "mdcn" else 4, resolution, resolution)
        x = torch.rand(shape, device=dev) * 2 - 1
        y = torch.rand(shape, device=dev) * 2 - 1
        times = []
        net.train()
        for i in range(steps + 1):
            sync()
            t = time.perf_counter()
            loss = (net(x) - y).abs().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sync()
            if i:
                times.append(time.perf_counter() - t)
        net.eval()
        with torch.no_grad():
            net(x)
            sync()
            t = time.perf_counter()
            net(x)
            sync()
            fwd = time.perf_counter() - t
        out[kind] = {"train_seconds_per_item": float(np.mean(times)) / b, "forward_seconds_per_item": fwd / b,
                     "parameters": int(count_parameters(net)), "batch": b}
        del net, opt
    return out


def measure_method(row: dict, repeats: int = 1) -> dict:
    """Time the per-model evaluation work on one rendered row: the joint projection of the
    partial cloud of input view 0 into the 8 views (``projection_seconds``), the fusion of 8
    views (``fusion_seconds``, on the ground-truth views) and one cloud's metrics with ICP
    (``metric_seconds``)."""
    import torch

    from common import camera
    from recon.ops import geometry, metrics
    from recon.ops.fusion import FusionConfig
    from recon.inference.reconstructor import fusion_for_resolution, oracle

    res = int(row["view_depth"].shape[-1])
    K = camera.intrinsics(res)
    E = camera.fixed_views()
    coord = torch.from_numpy(row["coord"][0].astype(np.float32)).permute(2, 0, 1)[None]
    rgb = torch.from_numpy(np.ascontiguousarray(row["rgb"][0])).permute(2, 0, 1)[None]
    mask = torch.from_numpy(np.asarray(row["mask"][0], bool))[None]
    t = time.perf_counter()
    for _ in range(repeats):
        pts, cols, valid = geometry.joint_texture_shape_mapping(coord, rgb, mask)
        geometry.joint_projection(pts, cols, K, E, res, res, U=5, valid=valid)
    t_proj = (time.perf_counter() - t) / repeats
    cfg = fusion_for_resolution(FusionConfig(), res)
    t = time.perf_counter()
    for _ in range(repeats):
        cloud = oracle(row["view_depth"], row["view_texture"], K, E, cfg)
    t_fuse = (time.perf_counter() - t) / repeats
    t = time.perf_counter()
    for _ in range(repeats):
        metrics.evaluate_cloud(cloud, row["points"], icp=True)
    t_metric = (time.perf_counter() - t) / repeats
    return {"projection_seconds": t_proj, "fusion_seconds": t_fuse, "metric_seconds": t_metric,
            "fused_points": int(len(cloud))}


def _counts_of(refs) -> dict:
    from datagen.sources import summarise

    return {c: {s: int(n) for s, n in d.items() if n} for c, d in summarise(refs).items()}


def plan_datasets(cfg: PaperConfig, steps: list[Step] | None = None) -> dict:
    """The builds of a run (the :class:`pipelines.task.Build` steps of ``steps``, default
    :func:`make_steps`) from the real source listings, measuring nothing.

    Returns ``{folder: (info, render settings, build seed, refs)}`` where ``info`` has
    ``name``, ``source``, ``source_type``, ``counts`` ({category: {split: n}}, zero
    counts left out), ``n_models``, ``n_train``, ``n_test``, ``views``, ``resolution``,
    ``seen`` and ``unseen`` (the catalogue's categories).
    """
    from datagen.build import plan as build_plan

    out = {}
    root = Path(cfg.out)
    for step in steps or make_steps(cfg):
        if not isinstance(step, Build):
            continue
        render, seed, _, refs = build_plan(step.entry, step.source_root, cfg.limit)
        counts = _counts_of(refs)
        cats = step.entry.get("categories") or {}
        info = {"name": step.dataset, "source": str(step.source_root), "source_type": step.source_type,
                "counts": counts, "n_models": len(refs), "n_train": sum(c.get("train", 0) for c in counts.values()),
                "n_test": sum(c.get("test", 0) for c in counts.values()),
                "views": int(render["views"]), "resolution": int(render["resolution"]),
                "seen": list(cats.get("seen") or []), "unseen": list(cats.get("unseen") or [])}
        out[step.out.relative_to(root).as_posix()] = (info, render, seed, refs)
    return out


def make_plan(cfg: PaperConfig, render_models: int = 2, train_steps: int = 2) -> dict:
    """The plan of a run: datasets, steps, sizes and times, measured on this machine.

    Args:
        cfg: the run's settings (sources, --limit, --jobs, --epochs, device). Measured with
            the datasets' render settings and the preset's net size at the data resolution,
            or, with ``cfg.tiny``, the tiny settings of the smoke run (:data:`TINY_RENDER`,
            :data:`TINY_NET`: seconds, for tests).
        render_models: models rendered per source. train_steps: timed training steps per net.

    Returns plain data (what ``plan.json`` holds): ``settings``, ``measure``, ``device``,
    ``datasets`` ({folder: name, counts {category: {split: n}}, n_models, n_train, n_test,
    bytes, build_seconds, measured}), ``nets``, ``method``, ``steps`` ([{name, task,
    help, items, seconds, bytes, note}]: each step's :meth:`~pipelines.steps.Step.estimate`),
    ``total_seconds``, ``total_bytes``.
    """
    from recon.nets import NET_SIZES
    from recon.train.config import PRESETS

    measure = "tiny" if cfg.tiny else "full"
    steps = make_steps(cfg)
    device = resolve_device(cfg.device)
    preset = PRESETS[cfg.preset]
    epochs = epochs_of(cfg) or preset["epochs"]

    listed = plan_datasets(cfg, steps)
    datasets: dict[str, dict] = {}
    rendered: dict[str, dict] = {}
    resolution = None
    for folder, (d, render, seed, refs) in listed.items():
        resolution = resolution or int(render["resolution"])
        mkey = d["source_type"] + json.dumps(render, sort_keys=True)
        if refs and mkey not in rendered:
            print(f"measuring: rendering {render_models} {d['source_type']} models at "
                  f"{render['resolution']} x {render['resolution']}, {render['views']} views, "
                  f"{render['spp']} spp ...", flush=True)
            rendered[mkey] = measure_render(refs, render, seed, render_models)
        m = rendered.get(mkey)
        d["seconds_per_model"] = m["seconds_per_model"] if m else 0.0
        d["bytes_per_model"] = m["bytes_per_model"] if m else 0.0
        d["stage2_bytes_per_row"] = m["stage2_bytes_per_row"] if m else 0.0
        d["measured_on"] = m["keys"] if m else []
        d["bytes"] = d["bytes_per_model"] * len(refs)
        d["build_seconds"] = d["seconds_per_model"] * len(refs) / max(1, int(cfg.jobs))
        datasets[folder] = d
    if not rendered:
        raise RuntimeError("the sources list no models at all: check --shapenet / --pix3d")

    size = dict(TINY_NET) if measure == "tiny" else dict(NET_SIZES[cfg.preset])
    print(f"measuring: {train_steps} training steps of each net ({size}) at {resolution} x {resolution} "
          f"on {device} ...", flush=True)
    nets = measure_nets(size, int(resolution), device, steps=train_steps)
    method = measure_method(next(iter(rendered.values()))["row"])
    measured = Measured(root=Path(cfg.out), datasets=datasets, nets=nets, method=method, epochs=epochs)
    steps = [{"name": s.name, "task": s.task, "help": s.help, **asdict(s.estimate(measured))} for s in steps]
    return {
        "settings": asdict(cfg), "measure": measure, "device": device, "epochs": epochs,
        "datasets": datasets, "nets": nets, "net_size": size, "method": method,
        "steps": steps, "total_seconds": float(sum(s["seconds"] for s in steps)),
        "total_bytes": float(sum(s["bytes"] for s in steps)),
    }


def format_plan(plan: dict) -> str:
    """The plan as text: dataset tables, the step table with estimates, the totals."""
    lines = [f"Plan of `python -m pipelines paper` (preset {plan['settings']['preset']}, {plan['epochs']} epochs, "
             f"device {plan['device']})", ""]
    if plan["measure"] == "tiny":
        lines += ["NOTE: tiny smoke settings (--tiny); the times and sizes below say nothing about a real "
                  "run of the paper's settings.", ""]
    for folder, d in plan["datasets"].items():
        lines.append(f"dataset {folder}: {d['name']} from {d['source']}: {d['n_models']} models, "
                     f"{d['views']} views at {d['resolution']} x {d['resolution']}, "
                     f"{fmt.size(d['bytes_per_model'])} and {d['seconds_per_model']:.1f} s per model "
                     f"(measured on {len(d['measured_on'])} models)")
        splits = ["train", "val", "test"]
        lines.append(f"  {'category':14s} {'group':7s} " + " ".join(f"{s:>6s}" for s in splits))
        for c, cnt in d["counts"].items():
            g = "seen" if c in d["seen"] else "unseen" if c in d["unseen"] else ""
            lines.append(f"  {c:14s} {g:7s} " + " ".join(f"{cnt.get(s, 0):6d}" for s in splits))
        missing = [c for c in d["seen"] + d["unseen"] if c not in d["counts"]]
        if missing:
            lines.append(f"  not in the source: {', '.join(missing)}")
        if d["name"] == "pix3d":
            lines.append(f"  {PIX3D_NOTE}")
        lines.append("")
    lines.append(f"{'step':22s} {'items':>8s} {'time':>10s} {'disk':>10s}  how")
    for s in plan["steps"]:
        lines.append(f"{s['name']:22s} {s['items']:8d} {fmt.duration(s['seconds']):>10s} "
                     f"{fmt.size(s['bytes']):>10s}  {s['note']}")
    lines += ["", f"total: {fmt.duration(plan['total_seconds'])} on this machine ({plan['device']}), "
                  f"{fmt.size(plan['total_bytes'])} on disk",
              "Times are extrapolated from the measurements (models x time per model; items x epochs x time per "
              "item at the measured batch size); a GPU with bigger batches is faster per item."]
    return "\n".join(lines)

