"""Random-access training reads from the shards against the same arrays in uncompressed .npy files.

Builds (or reuses, ``--data``) a dataset, then times random single-item reads of
the coord training items (rgb, coord, coord_mask of one input view) through
``recon.data.CoordDataset`` against reading the same arrays from one
uncompressed ``.npy`` per array and item (memory-mapped), in the same run, warm
page cache. Prints reads per second of each, the bytes per model on disk with
the chosen compression (and uncompressed), and last ``ratio=<shards / npy>``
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
from datagen.sources import catalogue_entry


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="an existing build folder (else a small one is built)")
    ap.add_argument("--reads", type=int, default=2000)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    data = Path(args.data) if args.data else tmp / "data"
    if not args.data:
        entry = catalogue_entry("demo")
        entry["source"] = {**entry["source"], "per_category": 3, "per_category_unseen": 2}
        entry["render"] = {**entry["render"], "resolution": 128, "views": 8, "spp": 8, "points": 100_000,
                           "shard_size": 8}
        build("bench-read", data, entry=entry, jobs=2, progress=False)
    from recon.data import CoordDataset

    ds = CoordDataset(str(data), split=None, views="all")
    n = len(ds)
    # the same arrays as .npy files, one per item and array
    npy = tmp / "npy"
    npy.mkdir()
    man = shards.read_manifest(data)
    idx = 0
    raw_bytes = 0
    for s in man["shards"]:
        with shards.open_shard(data / s["file"]) as f:
            for r in range(s["rows"]):
                for name in f:
                    if f[name].ndim > 1:
                        raw_bytes += f[name][r].nbytes
                for v in range(f["rgb"].shape[1]):
                    np.save(npy / f"{idx}_rgb.npy", f["rgb"][r, v])
                    np.save(npy / f"{idx}_coord.npy", f["coord"][r, v])
                    np.save(npy / f"{idx}_mask.npy", f["coord_mask"][r, v])
                    idx += 1
    rows = sum(s["rows"] for s in man["shards"])
    with shards.open_shard(data / man["shards"][0]["file"]) as f:
        comp = f["rgb"].compression or "uncompressed"
    disk = sum(s["bytes"] for s in man["shards"])
    rng = np.random.default_rng(0)
    order = rng.integers(0, min(n, idx), size=args.reads)
    for i in order[:50]:
        ds[int(i)]
    t = time.perf_counter()
    for i in order:
        ds[int(i)]
    t_h5 = time.perf_counter() - t

    import torch

    from recon.encoding import encode_rgb

    def npy_item(i):
        rgb = np.load(npy / f"{i}_rgb.npy", mmap_mode="r")
        coord = np.load(npy / f"{i}_coord.npy", mmap_mode="r")
        mask = np.load(npy / f"{i}_mask.npy", mmap_mode="r")
        return {"rgb": encode_rgb(torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)),
                "coord": torch.from_numpy(np.ascontiguousarray(coord, dtype=np.float32)).permute(2, 0, 1),
                "mask": torch.from_numpy(np.ascontiguousarray(mask))}

    for i in order[:50]:
        npy_item(int(i))
    t = time.perf_counter()
    for i in order:
        npy_item(int(i))
    t_npy = time.perf_counter() - t
    shutil.rmtree(tmp, ignore_errors=True)
    r_h5, r_npy = args.reads / t_h5, args.reads / t_npy
    print(f"{n} items ({rows} models); {args.reads} random reads, warm cache")
    print(f"shards ({comp}, one (row, view) per chunk, fletcher32): {r_h5:.0f} reads/s")
    print(f"uncompressed .npy (memory-mapped):            {r_npy:.0f} reads/s")
    print(f"bytes per model on disk: {disk / rows / 1e6:.2f} MB (uncompressed arrays: {raw_bytes / rows / 1e6:.2f} MB)")
    print(f"ratio={r_h5 / r_npy:.3f}")


if __name__ == "__main__":
    main()
