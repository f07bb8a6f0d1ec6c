"""Long-run checks (not part of the default test run); prints what it found.

1. Memory: render ``--models`` procedural models one after another in this one
   process (the build worker's loop: load, normalise, render, sample, project,
   ray-cast) and sample the RSS every 10 models; report the level after the
   first 50 and the growth after it (target: within 10%).
2. Kill and resume: build a small dataset, SIGKILL the build at random moments
   ``--kills`` times, resume it, and compare with an uninterrupted build:
   identical arrays and checksums, no lost or duplicated rows, no partial files.
3. The same for a training run: SIGKILL ``--kills`` times, resume, compare the final
   weights with an uninterrupted run.
4. Dask memory: a ``--backend dask`` build of ``--models`` procedural models on a local
   cluster of ``--jobs`` workers recycled every ``--recycle`` shards each; the summed RSS
   of the worker processes is sampled every 0.5 s; report the level over the first
   quarter of the run (after the first recycle) against the last quarter and the peak
   (target: within 10%).
"""

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil
import yaml


def memory_curve(n_models: int, res: int, views: int, spp: int) -> dict:
    from datagen.build import render_rows
    from datagen.procedural import CATEGORIES
    from datagen.render import RenderConfig
    from datagen.sources import ModelRef, make_extra

    cfg = RenderConfig(views=views, resolution=res, spp=spp)
    proc = psutil.Process()
    curve = []
    t0 = time.perf_counter()
    for i in range(n_models):
        cat = CATEGORIES[i % len(CATEGORIES)]
        ref = ModelRef(key=f"procedural/{cat}/{i}", category=cat, split="train",
                       extra=make_extra(category=cat, index=i, seed=0))
        rows, _, failures, _ = render_rows([ref], cfg, 0)
        assert not failures, failures
        if (i + 1) % 10 == 0:
            curve.append((i + 1, proc.memory_info().rss / 2**20))
            print(f"  {i + 1:5d} models  RSS {curve[-1][1]:8.1f} MiB  {time.perf_counter() - t0:7.1f} s", flush=True)
    base = dict(curve).get(50, curve[0][1])
    last = curve[-1][1]
    peak = max(r for _, r in curve)
    return {"after_50_mib": base, "last_mib": last, "peak_mib": peak, "growth_after_50": (last - base) / base,
            "peak_growth_after_50": (peak - base) / base}


def _worker_rss_mib(proc) -> float:
    """Summed RSS of the Dask worker processes below ``proc`` (the processes multiprocessing spawned)."""
    total = 0
    for c in proc.children(recursive=True):
        try:
            if any("spawn_main" in part for part in c.cmdline()):
                total += c.memory_info().rss
        except psutil.Error:
            pass
    return total / 2**20


def dask_memory(n_models: int, jobs: int, recycle: int, res: int, views: int, spp: int, shard_size: int = 4) -> dict:
    """Build ``n_models`` procedural models with the Dask backend (workers recycled) while sampling memory."""
    import math
    import threading

    from datagen.build import build
    from datagen.settings import BuildOptions
    from datagen.procedural import CATEGORIES

    cats = list(CATEGORIES)[:10]
    per = math.ceil(n_models / len(cats))
    entry = {"description": "soak", "source": {"type": "procedural", "seed": 0, "per_category": per},
             "categories": {"seen": cats, "unseen": []},
             "splits": {"rule": "sha256", "test_fraction": 0.1, "val_fraction": 0.0, "unseen": "test"},
             "render": {"views": views, "resolution": res, "spp": spp, "points": 1000, "shard_size": shard_size,
                        "U": 50, "elevation_range": [-30, 60], "seed": 0}}
    proc = psutil.Process()
    samples: list[tuple[float, float]] = []
    stop = threading.Event()

    def sample():
        t0 = time.perf_counter()
        while not stop.wait(0.5):
            r = _worker_rss_mib(proc)
            if r > 0:
                samples.append((time.perf_counter() - t0, r))

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        m = build("soak", Path(tmp) / "out",
                  BuildOptions(entry=entry, jobs=jobs, backend="dask", recycle=recycle, quiet=True))
    stop.set()
    th.join()
    rows = sum(s["rows"] for s in m["shards"])
    n = len(samples)
    first = [r for _, r in samples[n // 8: n // 4 + n // 8]]  # the first quarter after start-up
    last = [r for _, r in samples[-n // 4:]]
    base, end = float(np.median(first)), float(np.median(last))
    peak = max(r for _, r in samples[n // 8:])
    return {"models": rows, "failures": len(m["failures"]), "seconds": round(time.perf_counter() - t0, 1),
            "samples": n, "first_quarter_mib": round(base, 1), "last_quarter_mib": round(end, 1),
            "peak_mib": round(peak, 1), "growth": round((end - base) / base, 4),
            "peak_growth": round((peak - base) / base, 4)}


def kill_resume(kills: int, seed: int) -> dict:
    """SIGKILL one build again and again, resuming each time, until it completes; compare."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from datagen import shards
    from datagen.build import build
    from datagen.settings import BuildOptions
    from tests.datagen.test_build import assert_same_dataset

    tmp = Path(tempfile.mkdtemp())
    cat = tmp / "cat.yaml"
    cat.write_text(yaml.safe_dump({
        "schema_version": 1,
        "defaults": {"splits": {"rule": "sha256", "test_fraction": 0.2, "val_fraction": 0.0, "unseen": "test"},
                     "render": {"U": 50, "elevation_range": [-30, 60], "gt_method": "dense"}},
        "datasets": {"soak": {"description": "kill-and-resume soak set",
                              "source": {"type": "procedural", "seed": 3, "per_category": 8},
                              "categories": {"seen": ["chair", "car", "lamp", "table", "airplane"]},
                              "render": {"views": 2, "resolution": 32, "spp": 4, "points": 1000,
                                         "shard_size": 2, "seed": 7}}}}))
    ref = tmp / "ref"
    build("soak", ref, BuildOptions(catalogue=cat, quiet=True))
    out = tmp / "killed"
    cmd = [sys.executable, "-m", "datagen", "build", "soak", "--out", str(out), "--catalogue", str(cat), "--quiet"]
    rng = random.Random(seed)
    done_kills = 0
    finished_early = 0
    while done_kills < kills:
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(rng.uniform(1.5, 4.0))
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            done_kills += 1
            n = len(list(out.glob("shard-*.h5")))
            print(f"  kill {done_kills}: {n} of 20 shards on disk, {len(list(out.glob('*.partial')))} partial",
                  flush=True)
        else:
            finished_early += 1
            print("  the build completed before this kill: starting a new build to go on killing", flush=True)
            import shutil

            shutil.rmtree(out)
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert_same_dataset(ref, out)
    m = shards.read_manifest(out)
    keys = []
    for s in m["shards"]:
        with shards.open_shard(out / s["file"]) as f:
            keys += shards.decode_strings(f["key"][:])
    return {"kills": done_kills, "builds_completed_between_kills": finished_early, "rows": len(keys),
            "duplicates": len(keys) - len(set(keys)), "partial_files": len(list(out.glob("*.partial"))),
            "identical_to_uninterrupted": True}


def kill_resume_training(kills: int, seed: int) -> dict:
    """SIGKILL a small coord training at random moments, resume it, compare with an uninterrupted run."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    import torch

    from recon.train.checkpoint import load_checkpoint
    from tests.shardfixtures import make_fake_build

    tmp = Path(tempfile.mkdtemp())
    data = make_fake_build(tmp / "data", n_models=8, views=2, res=32)
    base = [sys.executable, "-m", "recon", "train", "coord", "--data", str(data), "--epochs", "60",
            "--decay-epochs", "30", "--batch-size", "2", "--n-down", "5", "--base", "8", "--save-every", "3",
            "--threads", "1", "--quiet"]
    ref = tmp / "ref"
    subprocess.run(base + ["--out", str(ref)], check=True, capture_output=True)
    out = tmp / "killed"
    rng = random.Random(seed)
    done_kills = 0
    while done_kills < kills:
        p = subprocess.Popen(base + ["--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        time.sleep(rng.uniform(2.5, 5.0))
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            done_kills += 1
            rows = (out / "loss.csv").read_text().count("\n") - 1 if (out / "loss.csv").exists() else 0
            print(f"  training kill {done_kills}: {rows} epoch rows logged so far", flush=True)
        elif (out / "model.ckpt").exists():
            print("  the training finished before the kill; starting over to kill again", flush=True)
            import shutil

            shutil.rmtree(out)
    subprocess.run(base + ["--out", str(out)], check=True, capture_output=True)
    a, _ = load_checkpoint(ref / "model.ckpt")
    b, _ = load_checkpoint(out / "model.ckpt")
    same = sorted(a) == sorted(b) and all(torch.equal(a[k], b[k]) for k in a)
    return {"kills": done_kills, "identical_final_weights": bool(same), "tensors": len(a)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=int, default=500)
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--skip-kill", action="store_true")
    ap.add_argument("--skip-train-kill", action="store_true")
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--jobs", type=int, default=2, help="Dask workers of the Dask memory run")
    ap.add_argument("--recycle", type=int, default=4, help="shards per worker between Dask worker restarts")
    args = ap.parse_args()
    if not args.skip_dask:
        print(f"dask memory: {args.models} models, {args.jobs} workers recycled every {args.recycle} shards each "
              f"({args.res} px, {args.views} views, {args.spp} spp)")
        dm = dask_memory(args.models, args.jobs, args.recycle, args.res, args.views, args.spp)
        print(f"dask memory: {dm}")
    if not args.skip_memory:
        print(f"memory: {args.models} procedural models in one process ({args.res} px, {args.views} views)")
        mem = memory_curve(args.models, args.res, args.views, args.spp)
        print(f"memory: {mem['after_50_mib']:.1f} MiB after 50 models, {mem['last_mib']:.1f} MiB at the end, "
              f"peak {mem['peak_mib']:.1f} MiB: growth {mem['growth_after_50'] * 100:+.1f}% "
              f"(peak {mem['peak_growth_after_50'] * 100:+.1f}%)")
    if not args.skip_kill:
        print(f"kill and resume: {args.kills} SIGKILLs")
        kr = kill_resume(args.kills, args.seed)
        print(f"kill and resume: {kr}")
    if not args.skip_train_kill:
        print(f"training kill and resume: {args.kills} SIGKILLs")
        tr = kill_resume_training(args.kills, args.seed)
        print(f"training kill and resume: {tr}")


if __name__ == "__main__":
    main()
