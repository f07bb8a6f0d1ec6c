"""Dataset build throughput: models per minute, the scaling efficiency from 1 to 2 workers,
the threads per worker, and the render defaults against the previous ones.

Builds the same procedural set from an in-memory catalogue entry (the ``demo`` set,
``--per-category`` models of each of its 19 categories) in the same run:

* ``--jobs 1`` with one thread (one core's work), then ``--jobs 1`` and ``--jobs 2`` at the
  render defaults (sampler and spp of ``datagen.render.RenderConfig``, or ``--sampler`` /
  ``--spp``), with the default threads per worker (the cores over the jobs,
  ``datagen.build.worker_threads``: on 2 cores one worker runs two threads, two workers one
  each);
* ``--jobs 2`` with every worker's Dr.Jit and numba pools at one thread per core (what
  each pool does by itself; skipped with ``--no-oversubscribed``);
* ``--jobs 2`` at the previous render defaults, independent sampler at 64 spp
  (skipped with ``--no-previous``).

Prints models per minute of each; the scaling efficiency from 1 to 2 workers,
rate(2 jobs at one thread each) / (2 rate(1 job at one thread)), which is how close two
cores come to twice the work of one; what ``--jobs 2`` gains over ``--jobs 1`` at the
defaults (one worker already renders with every core, so this is less than 2 by design);
and last ``ratio=<the scaling efficiency>``.
"""

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from datagen.build import THREADS_ENV, available_cores, build
from datagen.settings import BuildOptions
from datagen.render import RenderConfig
from datagen.sources import catalogue_entry


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-category", type=int, default=2)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--spp", type=int, default=RenderConfig.spp)
    ap.add_argument("--sampler", default=RenderConfig.sampler)
    ap.add_argument("--shard-size", type=int, default=4)
    ap.add_argument("--no-oversubscribed", action="store_true", help="skip the run with one thread per core per worker")
    ap.add_argument("--no-previous", action="store_true", help="skip the run at the previous render defaults")
    args = ap.parse_args()
    entry = catalogue_entry("demo")
    entry["source"] = {**entry["source"], "per_category": args.per_category, "per_category_unseen": args.per_category}
    base = {**entry["render"], "resolution": args.res, "views": args.views, "shard_size": args.shard_size,
            "points": 100_000}
    now = {**base, "spp": args.spp, "sampler": args.sampler}
    runs = [("--jobs 1, one thread", 1, 1, now), ("--jobs 1", 1, None, now), ("--jobs 2", 2, None, now)]
    if not args.no_oversubscribed:
        runs.append(("--jobs 2, one thread per core in each worker", 2, available_cores(), now))
    if not args.no_previous:
        runs.append(("--jobs 2, previous defaults (independent, 64 spp)", 2, None,
                     {**base, "spp": 64, "sampler": "independent"}))
    tmp = Path(tempfile.mkdtemp())
    rates = {}
    try:
        # warm this process's compiled kernels first, so that the first timed run is not charged for them
        build("bench", tmp / "warm", BuildOptions(entry={**entry, "render": now}, jobs=1, limit=2, quiet=True))
        for label, jobs, threads, render in runs:
            os.environ.pop(THREADS_ENV, None)
            if threads:
                os.environ[THREADS_ENV] = str(threads)
            t = time.perf_counter()
            m = build("bench", tmp / f"run{len(rates)}",
                      BuildOptions(entry={**entry, "render": render}, jobs=jobs, quiet=True))
            dt = time.perf_counter() - t
            os.environ.pop(THREADS_ENV, None)
            n = sum(s["rows"] for s in m["shards"])
            rates[label] = n / dt * 60
            print(f"{label}: {n} models in {dt:.1f} s = {rates[label]:.1f} models/min", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"{args.res} x {args.res}, {args.views} views, {args.sampler} {args.spp} spp, {available_cores()} cores")
    single = rates["--jobs 1, one thread"]
    efficiency = rates["--jobs 2"] / (2 * single)
    print(f"scaling efficiency from 1 to 2 workers (one thread each): {efficiency:.2f}")
    print(f"--jobs 2 over --jobs 1 at the default threads: {rates['--jobs 2'] / rates['--jobs 1']:.2f}")
    if not args.no_oversubscribed:
        over = rates["--jobs 2, one thread per core in each worker"]
        print(f"--jobs 2 with one thread per core in each worker over --jobs 2: {over / rates['--jobs 2']:.2f}")
    if not args.no_previous:
        prev = rates["--jobs 2, previous defaults (independent, 64 spp)"]
        print(f"models per minute at these settings over the previous defaults (2 jobs): {rates['--jobs 2'] / prev:.2f}")
    print(f"ratio={efficiency:.3f}")


if __name__ == "__main__":
    main()
