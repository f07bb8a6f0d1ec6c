"""Training input throughput: images per second the shard reader feeds the coord (2D-3D) and
the completion (MDCN) training steps through ``DataLoader(num_workers=k)`` at 256 px, against
the same loop over the same items held in memory, in the same run.

Data: a small procedural model build at the default render settings (256 px, 8 input views;
``--per-category`` models of each of the 13 seen categories, built with the package's build),
or ``--data``. The completion items come from a stage-2 folder written beside it with
``part_*`` = the model's ground-truth views (the stage-2 row layout, as
``pipelines/plan.py`` measures stage-2 bytes), so that no nets need training first.

For each kind, each of ``--workers`` and each source (shards through ``recon.data``, or the
decoded items in memory): shuffled epochs through one DataLoader with persistent workers
(as ``recon.train`` makes it), timed apart: the first epoch (worker start, shards opened,
each worker checking the checksums of the datasets it reads) and the later ones (steady
state), of

* ``loader``: the batches alone, every item (what the input side can deliver to a fast GPU);
* ``step``: a training step of the ``cpu-small`` net on every batch (forward, loss,
  backward, Adam; ``recon.train``'s net and loss) on this machine's CPU, over the first
  ``--step-batches`` batches' worth of items (a CPU step at 256 px takes seconds).

Training reads the shards with ``encoded=False`` (``recon.train``): a worker hands over
the stored arrays (uint8 colours, float16 coordinates, float32 depth) and the batch is
encoded on the training device (``recon.data.items.encode_batch``), 2.5x fewer bytes per coord
image through the DataLoader's shared memory than the float32 tensors of the encoded items.
The sources, each through the same DataLoader:

* ``shards``: the shards as training reads them (items as stored);
* ``memory``: the same stored items, read once and held in memory (the target's baseline:
  the same loop without the shards, so the ratio is the share of the DataLoader's own cost,
  collation into shared memory and the batch's trip to this process, in the reader's time);
* ``shards, encoded in the workers`` and ``memory, encoded``: the float32 items of
  ``encoded=True`` (the loop before training encoded on its device), for comparison.

The batches-alone loop leaves the encoding to the consumer (a GPU does it in well under a
millisecond per batch); the training-step loop encodes on this CPU before the step.
The reader decodes whole chunks itself (``recon.data.fastread``), without HDF5's chunk cache,
so later epochs decode every chunk again as an epoch over a large build does.

``--uncompressed`` adds the coord batches alone from an uncompressed copy of the same shards
(same chunks and values), beside the gzip shards and memory: what inflating costs the reader.

Prints images per second of each (an MDCN item is 8 views = 8 images), the ratios of the
batches alone at 2 workers, later epochs, and last ``ratio=<shards / memory>`` of the coord
batches alone at 2 workers, later epochs (target >= 0.8).
"""

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Subset

from datagen import shards
from datagen.build import build
from datagen.settings import BuildOptions
from datagen.sources import catalogue_entry
from recon.train.config import PRESETS, TrainConfig, net_spec, resolve_config
from recon.train.loop import _item_shape
from recon.train.losses import loss_fn, net_input
from recon.data.items import encode_batch
from recon.data.datasets import CoordDataset, ModelRows, Stage2Dataset
from recon.nets import build_net


class InMemory(Dataset):
    """The items of a dataset, read once and held in memory (encoded or as stored, as the dataset)."""

    def __init__(self, ds):
        self.items = [ds[i] for i in range(len(ds))]
        self.encoded = ds.encoded

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def _build(out: Path, per_category: int) -> None:
    entry = catalogue_entry("procedural")
    entry["source"] = {**entry["source"], "per_category": per_category, "per_category_unseen": 0}
    entry["render"] = {**entry.get("render", {}), "points": 10_000, "shard_size": 4}
    build("bench-train-throughput", out, BuildOptions(entry=entry, jobs=2, quiet=True))


def _stage2_from(data: Path, out: Path, rows_per_shard: int = 4) -> None:
    """A stage-2 folder with one row per model: part_* and view_* both the model's fixed views."""
    src = ModelRows(data)
    out.mkdir()
    entries = []
    for s0 in range(0, len(src), rows_per_shard):
        rows = [src.read(i, ("view_depth", "view_texture")) for i in range(s0, min(s0 + rows_per_shard, len(src)))]
        cols = {"key": [r["key"] for r in rows], "category": [r["category"] for r in rows],
                "split": ["train"] * len(rows), "view": np.zeros(len(rows), np.int32),
                "source_row": np.asarray([r["row"] for r in rows], np.int64),
                "part_depth": np.stack([r["view_depth"] for r in rows]),
                "part_texture": np.stack([r["view_texture"] for r in rows]),
                "view_depth": np.stack([r["view_depth"] for r in rows]),
                "view_texture": np.stack([r["view_texture"] for r in rows])}
        attrs = {"K": src.K, "view_extrinsic": src.view_extrinsic, "kind": "stage2"}
        entries.append(shards.write_shard(out / shards.shard_name(len(entries)), cols, attrs))
    shards.write_manifest(out, {"schema_version": shards.SCHEMA_VERSION, "kind": "stage2", "shards": entries,
                                "compression": dict(shards.COMPRESSION)})


def _uncompressed_copy(src: Path, out: Path) -> None:
    """``src`` (a model build) rewritten without compression: the same rows, chunks and values."""
    manifest = shards.read_manifest(src).plain()
    out.mkdir()
    entries = []
    for entry in manifest["shards"]:
        with shards.open_shard(src / entry["file"]) as f:
            cols = {k: shards.decode_strings(f[k][()]) if f[k].dtype.kind == "O" else f[k][()] for k in f}
            attrs = {k: v for k, v in f.attrs.items() if k not in ("checksums", "schema_version", "rows", "complete")}
        entries.append({**entry, **shards.write_shard(out / entry["file"], cols, attrs, compression=None)})
    manifest["shards"] = entries
    manifest["compression"] = {"filter": None}
    shards.write_manifest(out, manifest)


def _step_fn(kind: str, item: dict, batch_size: int):
    res, views = _item_shape(kind, item)
    cfg = resolve_config(kind, TrainConfig(preset="cpu-small", batch_size=batch_size), res)
    torch.manual_seed(0)
    net = build_net(kind, **net_spec(kind, cfg, views))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, betas=cfg.betas)

    def step(batch, encoded):
        if not encoded:
            batch = encode_batch(kind, batch)
        loss = loss_fn(kind, net(net_input(kind, batch)), batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return step


def _epoch(loader, step=None) -> tuple[int, float]:
    items = 0
    encoded = getattr(loader.dataset, "encoded", True)
    t = time.perf_counter()
    for batch in loader:
        if step is not None:
            step(batch, encoded)
        items += len(batch["key"])
    return items, time.perf_counter() - t


def _compare(sources: dict, batch_size: int, workers: int, epochs: int, step=None) -> dict:
    """name -> [(items, seconds) per epoch]: shuffled epochs through one DataLoader per source,
    the sources' epochs interleaved (so that a change of the machine's load hits both alike)."""
    loaders = {name: DataLoader(ds, batch_size=batch_size, shuffle=True, num_workers=workers, drop_last=True,
                                generator=torch.Generator().manual_seed(0), persistent_workers=workers > 0)
               for name, ds in sources.items()}
    out: dict = {name: [] for name in sources}
    for _ in range(epochs):
        for name, loader in loaders.items():
            out[name].append(_epoch(loader, step))
    return out


class Few(Subset):
    """The first items of a dataset (which says, as the dataset, whether its items are encoded)."""

    def __init__(self, ds, indices):
        super().__init__(ds, indices)
        self.encoded = ds.encoded


SOURCES = ("shards", "memory", "shards, encoded in the workers", "memory, encoded")


def run(kind: str, stored, encoded, batch_size: int, workers: list[int], epochs: int, images_per_item: int,
        step_batches: int, step_workers: list[int]) -> dict:
    all_sources = dict(zip(SOURCES, (stored, InMemory(stored), encoded, InMemory(encoded))))
    step = _step_fn(kind, encoded[0], batch_size)
    step(next(iter(DataLoader(all_sources["memory, encoded"], batch_size=batch_size))), True)  # warm up the net
    few = list(range(min(len(stored), step_batches * batch_size)))
    out = {}
    for mode, ks in (("loader", workers), ("step", step_workers)):
        for k in ks:
            sources = all_sources if mode == "loader" else {n: Few(d, few) for n, d in all_sources.items()}
            rates = {}
            for name, res in _compare(sources, batch_size, k, epochs, step if mode == "step" else None).items():
                first = res[0][0] * images_per_item / res[0][1]
                later = sum(n for n, _ in res[1:]) * images_per_item / max(sum(t for _, t in res[1:]), 1e-9)
                rates[name] = (first, later)
            out[(k, mode)] = rates
            for name in SOURCES:
                f, ll = rates[name]
                print(f"{kind:<6} workers={k} {mode:<6} {name:<31} first epoch {f:7.1f} img/s, later epochs "
                      f"{ll:7.1f} img/s", flush=True)
            (_, s1), (_, m1), (_, e1), (_, me1) = (rates[n] for n in SOURCES)
            print(f"{kind:<6} workers={k} {mode:<6} later epochs: shards / memory {s1 / m1:.3f}; shards over the "
                  f"float32 items: {s1 / e1:.2f}x the shards encoded in the workers, {s1 / me1:.2f}x memory, "
                  f"encoded", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="an existing 256 px model build (else a small one is built)")
    ap.add_argument("--per-category", type=int, default=1)
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    ap.add_argument("--epochs", type=int, default=3, help="epochs per figure (the first timed apart)")
    ap.add_argument("--step-batches", type=int, default=3, help="batches per epoch of the training-step runs")
    ap.add_argument("--step-workers", type=int, nargs="+", default=[2])
    ap.add_argument("--threads", type=int, default=0, help="torch threads of the training step (0: torch's default)")
    ap.add_argument("--uncompressed", action="store_true",
                    help="also the coord batches alone from an uncompressed copy of the shards (what the filter costs)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    tmp = Path(tempfile.mkdtemp())
    try:
        data = Path(args.data) if args.data else tmp / "data"
        if not args.data:
            t = time.perf_counter()
            _build(data, args.per_category)
            print(f"built {data} in {time.perf_counter() - t:.0f} s")
        _stage2_from(data, tmp / "stage2")
        coord = CoordDataset(data, split=None, views="all", encoded=False)
        mdcn = Stage2Dataset(tmp / "stage2", split=None, kind="mdcn", encoded=False)
        coord_f32 = CoordDataset(data, split=None, views="all")
        mdcn_f32 = Stage2Dataset(tmp / "stage2", split=None, kind="mdcn")
        res = coord.index.attrs.get("resolution")
        print(f"{len(coord)} coord items, {len(mdcn)} MDCN items ({res} px); torch threads {torch.get_num_threads()}; "
              f"{args.epochs} epochs per figure; {os.cpu_count()} cores")
        bs = {k: PRESETS["cpu-small"]["batch_size"][k] for k in ("coord", "mdcn")}
        coord_rates = run("coord", coord, coord_f32, bs["coord"], args.workers, args.epochs, 1, args.step_batches,
                          args.step_workers)
        mdcn_rates = run("mdcn", mdcn, mdcn_f32, bs["mdcn"], args.workers, args.epochs, 8, args.step_batches,
                         args.step_workers)
        k = 2 if 2 in args.step_workers else max(args.step_workers)
        for kind, rates in (("coord", coord_rates), ("mdcn", mdcn_rates)):
            r = rates[(k, "step")]
            print(f"{kind} training step, {k} workers, later epochs: {r['shards'][1] / r['memory'][1]:.3f}")
        k = 2 if 2 in args.workers else max(args.workers)
        r = mdcn_rates[(k, "loader")]
        print(f"mdcn batches alone, {k} workers, later epochs: {r['shards'][1] / r['memory'][1]:.3f}")
        if args.uncompressed:
            _uncompressed_copy(data, tmp / "plain")
            plain = CoordDataset(tmp / "plain", split=None, views="all", encoded=False)
            for name, r in _compare({"gzip shards": coord, "uncompressed shards": plain, "memory": InMemory(coord)},
                                    bs["coord"], k, args.epochs).items():
                rate = sum(n for n, _ in r[1:]) / max(sum(t for _, t in r[1:]), 1e-9)
                print(f"coord workers={k} loader {name:<20} later epochs {rate:7.1f} img/s", flush=True)
        r = coord_rates[(k, "loader")]
        print(f"coord batches alone, {k} workers, later epochs: ratio={r['shards'][1] / r['memory'][1]:.3f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
