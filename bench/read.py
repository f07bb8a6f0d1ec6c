"""Shard filters and random-access training reads.

Part 1, the filter: the first ``--models`` models of a build (``--data``, else a
small one is built at the default render settings) are written again through
:func:`datagen.shards.write_shard` with each candidate filter HDF5 ships
(deflate/gzip at several levels, shuffle on and off) and, for reference, LZF
(h5py's own), all with the same chunks (one (row, view) per chunk) and fletcher32,
and no compression (contiguous datasets, as ``write_shard`` writes them). For each:
bytes per model on disk, and the time of a random read of one input view (``rgb``,
``coord``, ``coord_mask`` of one view: a coord training item) and of one model's 8
fixed views (``view_depth``, ``view_texture``: a stage-2 / evaluation item), warm
page cache, through h5py (without its chunk cache) and through the training reader
(``recon.data.index.ShardReader``: whole chunks of deflate shards decoded by
``recon.data.fastread``, everything else through h5py). The default filter
(:data:`datagen.shards.COMPRESSION`) is marked.

Part 2, the reader: random single-item reads of the coord training items through
``recon.data.datasets.CoordDataset`` against reading the same arrays from one
uncompressed ``.npy`` per array and item (memory-mapped), in the same run, warm
page cache. Prints reads per second of each and last ``ratio=<shards / npy>``
(target: at least 0.5).
"""

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from datagen import shards
from datagen.build import build
from datagen.settings import BuildOptions
from datagen.sources import catalogue_entry

#: (label, compression, level, shuffle)
CANDIDATES = [
    ("none", None, 0, False),
    ("lzf", "lzf", 0, False),
    ("lzf+shuffle", "lzf", 0, True),
    *[(f"gzip-{lv}{s}", "gzip", lv, s == "+shuffle") for lv in (1, 3, 6, 9) for s in ("", "+shuffle")],
]


def _small_build(out: Path) -> None:
    entry = catalogue_entry("procedural")  # the default render settings (256 px, 8 views)
    build("bench-read", out, BuildOptions(entry=entry, limit=1, jobs=2, quiet=True))


def _model_columns(data: Path, n: int) -> tuple[dict, dict]:
    """Columns and attributes of the first ``n`` models of a build, as a build writes them."""
    man = shards.read_manifest(data)
    cols: dict = {}
    attrs: dict = {}
    got = 0
    for s in man["shards"]:
        with shards.open_shard(data / s["file"]) as f:
            if not attrs:
                attrs = {k: f.attrs[k] for k in ("K", "view_extrinsic", "resolution") if k in f.attrs}
            take = min(n - got, s["rows"])
            for name in f:
                v = f[name][:take]
                if f[name].dtype.kind == "O":
                    v = shards.decode_strings(v)
                cols.setdefault(name, []).append(v)
            got += take
        if got >= n:
            break
    out = {}
    for k, parts in cols.items():
        out[k] = sum(parts, []) if isinstance(parts[0], list) else np.concatenate(parts)
    return out, attrs


def _time_reader(path: Path, picks: list, fixed_reads: int) -> tuple[float, float]:
    """:func:`_time_reads` through ``recon.data.index.ShardReader`` (what training reads with)."""
    from recon.data.index import ShardReader

    reader = ShardReader(path.parent, rdcc_nbytes=0)  # as over a large build: no chunk read twice
    cols = ("rgb", "coord", "coord_mask")
    for r, v in picks[:10]:  # warm up (and the checksums, once per process)
        reader.read(path.name, r, cols, {c: v for c in cols})
        reader.read(path.name, r, ("view_depth", "view_texture"))
    t = time.perf_counter()
    for r, v in picks:
        reader.read(path.name, r, cols, {c: v for c in cols})
    one = (time.perf_counter() - t) / len(picks)
    t = time.perf_counter()
    for r, _ in picks[:fixed_reads]:
        reader.read(path.name, r, ("view_depth", "view_texture"))
    fixed = (time.perf_counter() - t) / fixed_reads
    reader.close()
    return one * 1e3, fixed * 1e3


def _time_reads(path: Path, rows: int, views: int, reads: int, rng) -> tuple[float, float, float, float]:
    """Mean ms of one random input-view read and of one random 8-fixed-view read, through
    h5py and through the training reader. HDF5's chunk cache is off for the h5py reads: over
    a large build a random read never finds its chunk there (the training reader has none)."""
    with shards.open_shard(path, rdcc_nbytes=0) as f:
        rgb, coord, cmask, vd, vt = (f[k] for k in ("rgb", "coord", "coord_mask", "view_depth", "view_texture"))
        picks = [(int(r), int(v)) for r, v in zip(rng.integers(0, rows, reads), rng.integers(0, views, reads))]
        for r, v in picks[:10]:  # warm up
            rgb[r, v], coord[r, v], cmask[r, v]
        t = time.perf_counter()
        for r, v in picks:
            rgb[r, v], coord[r, v], cmask[r, v]
        one = (time.perf_counter() - t) / reads
        fixed_reads = max(reads // 4, 10)
        t = time.perf_counter()
        for r, _ in picks[:fixed_reads]:
            vd[r], vt[r]
        fixed = (time.perf_counter() - t) / fixed_reads
    return (one * 1e3, fixed * 1e3) + _time_reader(path, picks, fixed_reads)


def filters(data: Path, tmp: Path, n_models: int, reads: int) -> None:
    cols, attrs = _model_columns(data, n_models)
    n = len(cols["key"])
    views = cols["rgb"].shape[1]
    res = cols["rgb"].shape[2]
    raw = sum(np.asarray(v).nbytes for v in cols.values() if not isinstance(v, list)) / n
    default = shards.COMPRESSION
    print(f"filters: {n} models, {res} px, {views} input views; uncompressed arrays {raw / 1e6:.2f} MB per model; "
          f"chunks one (row, view), fletcher32; {reads} random reads each, warm cache")
    print(f"{'':<33} {'1 input view ms':>16} {'8 fixed views ms':>17}")
    print(f"{'filter':<15} {'MB/model':>9} {'vs lzf':>7} {'h5py':>8} {'reader':>7} {'h5py':>8} {'reader':>8} "
          f"{'write s':>8}")
    results = {}
    for label, comp, level, shuffle in CANDIDATES:
        path = tmp / f"{label}.h5"
        t = time.perf_counter()
        info = shards.write_shard(path, cols, attrs, compression=comp, compression_level=level or 1, shuffle=shuffle)
        wt = time.perf_counter() - t
        one, fixed, r_one, r_fixed = _time_reads(path, n, views, reads, np.random.default_rng(0))
        results[label] = (info["bytes"] / n, one, fixed, wt, r_one, r_fixed)
        path.unlink()
    lzf = results["lzf"][0]
    want = f"gzip-{default['level']}{'+shuffle' if default['shuffle'] else ''}"
    for label, (b, one, fixed, wt, r_one, r_fixed) in results.items():
        mark = "  <- default" if label == want else ""
        print(f"{label:<15} {b / 1e6:9.2f} {b / lzf:7.2f} {one:8.2f} {r_one:7.2f} {fixed:8.2f} {r_fixed:8.2f} "
              f"{wt / n:8.2f}{mark}")
    b, one, fixed, _, r_one, r_fixed = results[want]
    print(f"default {want}, the training reader against h5py: one-view read ratio={r_one / one:.3f}, "
          f"8-view read ratio={r_fixed / fixed:.3f}; against uncompressed: one-view "
          f"{r_one / results['none'][4]:.3f}, 8-view {r_fixed / results['none'][5]:.3f}")
    print(f"default {want} against lzf: bytes ratio={b / lzf:.3f}, one-view read ratio={one / results['lzf'][1]:.3f}, "
          f"8-view read ratio={fixed / results['lzf'][2]:.3f}")


def reader(data: Path, tmp: Path, reads: int) -> None:
    import torch

    from recon.data.datasets import CoordDataset

    torch.set_num_threads(1)  # as in a DataLoader worker (on a busy machine, more threads stall)

    ds = CoordDataset(str(data), split=None, views="all")
    n = len(ds)
    rng = np.random.default_rng(0)
    order = [int(i) for i in rng.integers(0, n, size=reads)]
    # the same arrays as .npy files, one per item and array (only the items read)
    npy = tmp / "npy"
    npy.mkdir()
    for i in sorted(set(order)):
        g, v = (int(x) for x in ds.items[i])
        name, row = ds.index.locate(g)
        r = ds.reader.read(name, row, ("rgb", "coord", "coord_mask"), {c: v for c in ("rgb", "coord", "coord_mask")})
        np.save(npy / f"{i}_rgb.npy", r["rgb"])
        np.save(npy / f"{i}_coord.npy", r["coord"])
        np.save(npy / f"{i}_mask.npy", r["coord_mask"])
    with shards.open_shard(data / ds.index.files[0]) as f:
        comp = f["rgb"].compression or "uncompressed"
        comp += "+shuffle" if f["rgb"].shuffle else ""
    for i in order[:50]:
        ds[i]
    t = time.perf_counter()
    for i in order:
        ds[i]
    t_h5 = time.perf_counter() - t

    from recon.data.items import coord_item

    def npy_item(i):  # the same item from the .npy files, decoded by the same function
        return coord_item(np.load(npy / f"{i}_rgb.npy", mmap_mode="r"), np.load(npy / f"{i}_coord.npy", mmap_mode="r"),
                          np.load(npy / f"{i}_mask.npy", mmap_mode="r"))

    for i in order[:50]:
        npy_item(i)
    t = time.perf_counter()
    for i in order:
        npy_item(i)
    t_npy = time.perf_counter() - t
    r_h5, r_npy = reads / t_h5, reads / t_npy
    print(f"reader: {n} items; {reads} random reads, warm cache")
    print(f"shards ({comp}, one (row, view) per chunk, fletcher32): {r_h5:.0f} reads/s")
    print(f"uncompressed .npy (memory-mapped):            {r_npy:.0f} reads/s")
    print(f"ratio={r_h5 / r_npy:.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="an existing build folder (else a small one is built)")
    ap.add_argument("--models", type=int, default=8, help="models written with each candidate filter")
    ap.add_argument("--reads", type=int, default=400)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        data = Path(args.data) if args.data else tmp / "data"
        if not args.data:
            _small_build(data)
        filters(data, tmp, args.models, args.reads)
        reader(data, tmp, args.reads)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
