"""The whole ``render`` of one model against the bare Mitsuba render of its 8 RGB views.

Same variant, same spp, same views, in the same run. "Ours" is everything
``datagen render`` does for one model (load and normalise the mesh, render the
8 input views, sample the points, project the ground-truth maps, object
coordinates, the ray-traced check, write the shard, manifest and preview);
the baseline is ``render_rgb_bare`` of the same 8 views. The ratio's target
is at most 1.3. Prints both times (wall, and the CPU seconds of all threads, which
other load disturbs less), the variant, and last ``ratio=<value>`` (the wall-time
ratio, the largest over the ``--model`` list).

``--fixed-edges centre|coverage`` renders the fixed views by that edge rule (``gt.fixed_edges``,
which has no command-line option; default: the setting's default), to measure what the coverage
rule costs: run it once with each.
"""

import argparse
import contextlib
import dataclasses
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from datagen import shards

from common import camera
from datagen.build import mesh_for_ref, parse_model_spec
from datagen.mitsuba import render_rgb_bare, select_variant
from datagen.render import RenderConfig
from datagen.settings import FIXED_EDGE_RULES, GTConfig


@contextlib.contextmanager
def fixed_edges(rule: str | None):
    """``datagen render`` (in this process) with the fixed views' edge rule ``rule`` (None: as configured)."""
    import datagen.render as R

    if rule is None:
        yield
        return
    real = R.render_model

    def render_model(mesh, config, seed, scene=None):
        return real(mesh, dataclasses.replace(config, gt=dataclasses.replace(config.gt, fixed_edges=rule)), seed,
                    scene)

    R.render_model = render_model
    try:
        yield
    finally:
        R.render_model = real


def measure(model: str, args, variant: str) -> float:
    """Median times of the whole render command and of the bare RGB render of one model; prints them."""
    from datagen import __main__ as cli

    tmp = Path(tempfile.mkdtemp())
    t_ours, t_bare, t_steps, c_ours, c_bare = [], [], [], [], []
    for r in range(args.repeat + 1):  # the first round warms up (compilation, caches)
        out = tmp / f"r{r}"
        t, c = time.perf_counter(), time.process_time()
        with fixed_edges(args.fixed_edges):
            rc = cli.main(["render", model, "--out", str(out), "--res", str(args.res), "--spp", str(args.spp),
                           "--sampler", args.sampler,
                           "--seed", "0"])
        dt, dc = time.perf_counter() - t, time.process_time() - c
        assert rc == 0
        steps = shards.read_manifest(out).raycast_agreement["timings"]
        # the same 8 views, bare
        mesh = mesh_for_ref(parse_model_spec(model))
        ss = np.random.SeedSequence(0)
        s_views, _, _, s_render = (int(s.generate_state(1)[0]) for s in ss.spawn(4))
        E = camera.random_views(8, s_views)
        t, c = time.perf_counter(), time.process_time()
        render_rgb_bare(mesh, E, args.res, args.spp, s_render % (2**31), sampler=args.sampler)
        db, dcb = time.perf_counter() - t, time.process_time() - c
        if r > 0:
            t_ours.append(dt)
            t_bare.append(db)
            t_steps.append(steps)
            c_ours.append(dc)
            c_bare.append(dcb)
    shutil.rmtree(tmp, ignore_errors=True)
    ours, bare = float(np.median(t_ours)), float(np.median(t_bare))
    rule = args.fixed_edges or GTConfig().fixed_edges
    print(f"model {model}, 8 views at {args.res} x {args.res}, {args.sampler} {args.spp} spp, variant {variant}, "
          f"fixed views by the {rule} rule")
    print(f"  bare Mitsuba RGB render of the 8 views: {bare:.3f} s (median of {args.repeat})")
    print(f"  whole render command:                   {ours:.3f} s (median of {args.repeat})")
    print(f"  everything beyond the RGB render:       {ours - bare:.3f} s")
    cpu_ours, cpu_bare = float(np.median(c_ours)), float(np.median(c_bare))
    # CPU seconds of this process (every thread): less disturbed than wall time by other load
    print(f"  CPU time, all threads: bare {cpu_bare:.3f} s, whole {cpu_ours:.3f} s, beyond the RGB render "
          f"{cpu_ours - cpu_bare:.3f} s (CPU/wall: bare {cpu_bare / bare:.2f}, whole {cpu_ours / ours:.2f})")
    med = {k: float(np.median([s[k] for s in t_steps])) for k in t_steps[0]}
    print("    inside render_model (medians): " + ", ".join(f"{k} {med[k]:.3f} s" for k in med if k not in ("rgb", "total"))
          + f"; scene set-up and close, mesh loading, shard, manifest and preview: {ours - med['total']:.3f} s"
          + f" (its RGB render: {med['rgb']:.3f} s)")
    print(f"  {model}: ratio {ours / bare:.3f}", flush=True)
    return ours / bare


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", nargs="+", default=["procedural/chair/0"],
                    help="one or more models (mesh files or procedural/<category>/<index>); ratio= is the largest")
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--spp", type=int, default=RenderConfig.spp)
    ap.add_argument("--sampler", default=RenderConfig.sampler)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fixed-edges", choices=FIXED_EDGE_RULES, default=None,
                    help=f"the fixed views' edge rule (gt.fixed_edges; default {GTConfig().fixed_edges})")
    args = ap.parse_args()
    variant = select_variant()
    ratios = [measure(m, args, variant) for m in args.model]
    print(f"ratio={max(ratios):.3f}")


if __name__ == "__main__":
    main()
