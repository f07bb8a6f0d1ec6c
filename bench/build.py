"""Dataset build throughput: models per minute with 1 and 2 workers, and the scaling efficiency.

Builds the same procedural set twice (``--jobs 1`` and ``--jobs 2``, loky backend) from
an in-memory catalogue entry at the render settings given, in the same run.
Prints models per minute of each, efficiency = rate(2) / (2 rate(1)), and last
``ratio=<rate(2) / rate(1)>``.
"""

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from datagen.build import build
from datagen.sources import catalogue_entry


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-category", type=int, default=4)
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--spp", type=int, default=32)
    ap.add_argument("--shard-size", type=int, default=4)
    args = ap.parse_args()
    entry = catalogue_entry("demo")
    entry["source"] = {**entry["source"], "per_category": args.per_category, "per_category_unseen": args.per_category}
    entry["render"] = {**entry["render"], "resolution": args.res, "views": args.views, "spp": args.spp,
                       "shard_size": args.shard_size, "points": 100_000}
    tmp = Path(tempfile.mkdtemp())
    rates = {}
    n = None
    for jobs in (1, 2):
        out = tmp / f"j{jobs}"
        t = time.perf_counter()
        m = build("bench", out, entry=entry, jobs=jobs, progress=False)
        dt = time.perf_counter() - t
        n = sum(s["rows"] for s in m["shards"])
        rates[jobs] = n / dt * 60
        print(f"--jobs {jobs}: {n} models in {dt:.1f} s = {rates[jobs]:.1f} models/min")
    shutil.rmtree(tmp, ignore_errors=True)
    eff = rates[2] / (2 * rates[1])
    print(f"{args.res} x {args.res}, {args.views} views, {args.spp} spp; scaling efficiency with 2 workers: {eff:.2f}")
    print(f"ratio={rates[2] / rates[1]:.3f}")


if __name__ == "__main__":
    main()
