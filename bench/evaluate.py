"""Evaluation throughput: models per minute of ``recon evaluate`` at 1 and at 2 worker processes
(one thread each), the scaling efficiency, and the paper's evaluation projected from them.

In the same run: a build of the demo's categories at ``--res`` (256 by default: the paper's
resolution; ``--per-category`` models of each of its 19 categories, every one evaluated), the
demo's three nets (its ``cpu-small`` preset at that resolution, trained ``--steps`` steps so that
they predict masks and clouds of the usual sizes; ``--runs`` takes trained ones instead), then
``recon evaluate`` of the nets with ICP as the demo runs it (``--icp-iterations``):

* one process, torch, numba's loops and the nearest-neighbour queries on one thread (one core's work);
* ``--jobs 2`` (two loky processes, one thread each), which also starts the workers and loads
  the nets in each (counted: it is what a user waits for).

Both evaluate the same first models, a whole number of ``--batch-size`` batches for each of the two
workers (a last, shorter batch would measure the split of the work, not its scaling).

Each runs ``--repeat`` times, alternating, each time in a new interpreter (the machine may be
shared: the fastest try of each counts). Prints models per minute of each, the seconds per model in the nets and in the metrics, the
scaling efficiency rate(2 workers) / (2 rate(1 worker)), whether the two reports' tables are
identical, the paper's evaluation projected on 32 cores and on a GPU node (nets on the GPU,
metrics on its ``--gpu-node-cores`` cores; ``--paper-nets``: also with the paper-size nets'
forward time, measured here on one thread, instead of the demo's), and last
``ratio=<the scaling efficiency>``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: the paper's test items: ShapeNet's 13 seen categories in the 3D-R2N2 test split, and Pix3D's
#: seen and unseen photographs
PAPER_ITEMS = {"ShapeNet seen test models": 8762, "Pix3D seen photos": 4476, "Pix3D unseen photos": 1048}


def build_data(folder: Path, per_category: int, res: int) -> Path:
    from datagen.build import build
    from datagen.settings import BuildOptions
    from datagen.sources import catalogue_entry

    entry = catalogue_entry("demo")
    entry["source"] = {**entry["source"], "per_category": per_category, "per_category_unseen": per_category}
    entry["render"] = {**entry["render"], "resolution": res, "shard_size": 8}
    build("bench", folder, BuildOptions(entry=entry, jobs=2, quiet=True))
    return folder


def train_nets(data: Path, folder: Path, steps: int) -> list[str]:
    """The demo's coord, MDCN and MTDCN nets (cpu-small preset), trained ``steps`` steps each."""
    from recon.data.stage2_build import Stage2Options, make_stage2
    from recon.train.config import TrainConfig
    from recon.train.loop import train

    def cfg(batch, mask_head=False):
        return TrainConfig(preset="cpu-small", max_steps=steps, batch_size=batch, evaluate=False, quiet=True,
                           device="cpu", mask_head=mask_head)

    train("coord", data, folder / "coord", cfg(16))
    make_stage2(data, folder / "coord", folder / "coord", folder / "stage2",
                Stage2Options(measure_good_on_train=False, device="cpu"))
    for kind in ("mdcn", "mtdcn"):
        train(kind, folder / "stage2", folder / kind, cfg(4, mask_head=True))
    return [str(folder / k) for k in ("coord", "mdcn", "mtdcn")]


def timed_evaluation(data: Path, runs: list[str], out: Path, jobs: int, icp_iterations: int, batch: int,
                     limit: int) -> dict:
    from recon.evaluation.scoring import EvaluateOptions, evaluate
    from recon.ops import metrics

    before = metrics.set_threads(1)  # one process: its queries on one thread as well
    try:
        t0 = time.perf_counter()
        report = evaluate(data, runs, out, EvaluateOptions(split="all", jobs=jobs, icp_iterations=icp_iterations,
                                                            batch_size=batch, limit=limit, progress=False))
        wall = time.perf_counter() - t0
    finally:
        metrics.set_threads(before)
    n = report["n_models"]
    t = report["timing"]
    return {"models": n, "wall": wall, "processes": t["worker_processes"], "per_minute": 60.0 * n / wall,
            "nets": t["reconstruct_seconds_per_model"], "metrics": t["metrics_seconds_per_model"],
            "start": t["worker_start_seconds"], "tail": t["worker_tail_seconds"], "before": wall - t["seconds"]}


def timed_in_fresh_process(data: Path, runs: list[str], out: Path, jobs: int, icp_iterations: int, batch: int,
                           limit: int) -> dict:
    """:func:`timed_evaluation` in a new interpreter, for either number of workers: every try starts
    from the same state (a fresh process, as the workers are), not after the tries before it."""
    args = {"data": str(data), "runs": list(runs), "out": str(out), "jobs": jobs, "icp_iterations": icp_iterations,
            "batch": batch, "limit": limit}
    # one thread for numba's parallel loops (the joint projection) and OpenMP in this process too, as
    # joblib gives its workers (cores // workers): one core's work for the one-process figure
    env = {**os.environ, **{k: "1" for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                             "OPENBLAS_NUM_THREADS")}}
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--one", json.dumps(args)],
                          capture_output=True, text=True, env=env)
    lines = [x for x in proc.stdout.splitlines() if x.startswith(_RESULT)]
    if proc.returncode or not lines:
        raise SystemExit(f"the evaluation with {jobs} worker(s) failed:\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1][len(_RESULT):])


_RESULT = "RESULT "


def _tables(out: Path) -> tuple:
    body = json.loads((out / "metrics.json").read_text())
    body.pop("timing")
    return (out / "metrics.csv").read_text(), body


def paper_nets_seconds(res: int) -> float:
    """Forward seconds of the paper-size coord, MDCN and MTDCN nets for one model (one input
    view, its 8 views), on one torch thread (:func:`pipelines.plan.measure_nets`)."""
    import torch

    from pipelines.plan import measure_nets

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        m = measure_nets({}, res, steps=1, batch={"coord": 1, "mdcn": 1, "mtdcn": 1})
    finally:
        torch.set_num_threads(before)
    return sum(v["forward_seconds_per_item"] for v in m.values())


def project(one: dict, efficiency: float, gpu_cores: int, nets: float | None = None) -> list[str]:
    """The paper's evaluation time from the one-worker seconds per model (``nets``: the nets'
    seconds per model instead of the measured ones)."""
    from common.format import duration

    items = sum(PAPER_ITEMS.values())
    net_s = one["nets"] if nets is None else nets
    per = net_s + one["metrics"]
    lines = [f"paper's evaluation: {items:,} items ({', '.join(f'{v:,} {k}' for k, v in PAPER_ITEMS.items())}) "
             f"x {per:.2f} s per item on one core ({net_s:.2f} s nets"
             f"{' of the paper size' if nets is not None else ''}, {one['metrics']:.2f} s metrics)"]
    for cores in (2, 32):
        lines.append(f"  {cores} cores ({cores} workers, efficiency {efficiency:.2f}): "
                     f"{duration(items * per / (cores * efficiency))}")
    lines.append(f"  GPU node ({gpu_cores} cores, nets on the GPU, metrics on the cores): "
                 f"{duration(items * one['metrics'] / (gpu_cores * efficiency))} (the nets' share left out)")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-category", type=int, default=6, help="models of each of the demo's 19 categories")
    ap.add_argument("--batch-size", type=int, default=4, help="models per task (the evaluation's --batch-size)")
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--steps", type=int, default=30, help="training steps of each net")
    ap.add_argument("--runs", nargs="*", default=None, help="trained coord, mdcn and mtdcn runs at --res instead")
    ap.add_argument("--data", default=None, help="a built folder at the runs' resolution instead of the bench's build")
    ap.add_argument("--icp-iterations", type=int, default=20, help="as the demo (pipelines/demo.py)")
    ap.add_argument("--gpu-node-cores", type=int, default=16)
    ap.add_argument("--paper-nets", action="store_true",
                    help="also project with the paper-size nets' forward time (measured on one thread)")
    ap.add_argument("--repeat", type=int, default=3, help="tries of each, alternating; the fastest of each counts")
    ap.add_argument("--keep", default=None, help="keep the build, runs and reports in this folder")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)  # one timed evaluation (JSON arguments)
    args = ap.parse_args(argv)
    if args.one:
        a = json.loads(args.one)
        r = timed_evaluation(Path(a["data"]), a["runs"], Path(a["out"]), a["jobs"], a["icp_iterations"], a["batch"],
                             a["limit"])
        print(_RESULT + json.dumps(r), flush=True)
        return 0
    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-evaluate-"))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        t0 = time.perf_counter()
        data = Path(args.data) if args.data else build_data(tmp / "data", args.per_category, args.res)
        runs = args.runs or train_nets(data, tmp / "runs", args.steps)
        print(f"data {data}, runs {', '.join(runs)} ({time.perf_counter() - t0:.0f} s to prepare)", flush=True)
        from recon.data.datasets import ModelRows

        # whole batches, as many for each worker: the bench measures the scaling, not the last batch
        limit = len(ModelRows(data, None)) // (2 * args.batch_size) * 2 * args.batch_size
        rates, same = {}, True
        for rep in range(args.repeat):
            for jobs in (1, 2):
                out = tmp / f"report-{jobs}"
                shutil.rmtree(out, ignore_errors=True)
                r = timed_in_fresh_process(data, runs, out, jobs, args.icp_iterations, args.batch_size, limit)
                if jobs not in rates or r["wall"] < rates[jobs]["wall"]:
                    rates[jobs] = r
                print(f"  try {rep + 1}: "f"{jobs} worker{'s' if jobs > 1 else ''} (one thread each): {r['models']} models in "
                      f"{r['wall']:.1f} s, {r['per_minute']:.1f} models/min (per model: nets {r['nets']:.2f} s, "
                      f"metrics {r['metrics']:.2f} s; {r['processes']} worker process(es) ran its batches; the "
                      f"parent's preparation {r['before']:.1f} s, then per worker {r['start']:.1f} s until its first "
                      f"task and {r['tail']:.1f} s after its last)", flush=True)
            same = same and _tables(tmp / "report-1") == _tables(tmp / "report-2")
        for jobs, r in rates.items():
            print(f"{jobs} worker{'s' if jobs > 1 else ''}, the fastest of {args.repeat}: {r['per_minute']:.1f} models/min")
        efficiency = rates[2]["per_minute"] / (2 * rates[1]["per_minute"])
        work = (rates[1]["nets"] + rates[1]["metrics"]) / (rates[2]["nets"] + rates[2]["metrics"])
        print(f"seconds of work per model, 1 worker / 2 workers: {work:.3f} (what two processes cost each other; "
              "the rest of the efficiency is the workers' start and the parent's share)")
        print(f"scaling efficiency 1 -> 2 workers: {efficiency:.3f}; tables identical: {same}")
        for line in project(rates[1], efficiency, args.gpu_node_cores):
            print(line)
        if args.paper_nets:
            for line in project(rates[1], efficiency, args.gpu_node_cores, paper_nets_seconds(args.res)):
                print(line)
        print(f"ratio={efficiency:.4f}")
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
