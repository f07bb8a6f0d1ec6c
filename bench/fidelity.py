"""Fidelity of the ground-truth maps on every mesh under a folder, against an independent ray cast.

Each mesh file under DIR (OBJ, OFF, PLY, STL, GLB, GLTF) goes through
``python -m datagen render`` (in this process); its shard is read back and its
maps are checked through the shard's own cameras against an Embree ray cast
(``datagen.groundtruth.fidelity``): worst view of the RGB mask IoU, the coordinate mask IoU,
the mean coordinate error, the fixed-view mask IoU (against 4 x 4 supersampled rays under the build's
``gt.fixed_edges: coverage``, the centre rays under ``centre``), the fixed-view depth
median error and off fraction,
and the stored points' distance to the surface. One line per mesh, then
``ratio=<share of the rendered meshes meeting every target>`` last.

With ``--compare paper`` the paper's plain projection (``--gt paper``) is
measured beside the default method. Where DIR holds a ``PROVENANCE.yaml`` whose
entries say ``expect: refuse ...``, those files must be refused (they do not
count in the ratio); any other refusal counts as a miss.

    python bench/fidelity.py tests/corpus
    python bench/fidelity.py tests/corpus --compare paper --json fidelity.json
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from datagen import shards

from datagen.build import mesh_for_ref, parse_model_spec
from datagen.groundtruth import fidelity
from datagen.render import RenderConfig

COLUMNS = [("rgb_mask_iou", "rgbIoU", "{:.4f}"), ("coord_mask_iou", "crdIoU", "{:.4f}"),
           ("coord_mean_error", "crdErr", "{:.4f}"), ("fixed_mask_iou", "fxIoU", "{:.4f}"),
           ("depth_median_error", "dMed", "{:.4f}"),
           ("depth_off_fraction", "dOff", "{:.4f}"), ("points_off_surface", "ptsOff", "{:.0e}")]


def render_and_check(path: Path, out: Path, args, gt: str) -> tuple[dict | None, str]:
    """(figures, "") of one mesh, or (None, the one-line refusal)."""
    from datagen import __main__ as cli

    err = io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = cli.main(["render", str(path), "--out", str(out), "--res", str(args.res), "--views", str(args.views),
                       "--spp", str(args.spp), "--sampler", args.sampler, "--gt", gt, "--force"])
    dt = time.perf_counter() - t
    if rc != 0:
        lines = [ln for ln in err.getvalue().splitlines() if ln.startswith("error")]
        return None, (lines[-1] if lines else f"exit status {rc}")
    with h5py.File(out / "shard-00000.h5", "r") as f:
        row = {k: f[k][0] for k in ("mask", "in_extrinsic", "coord", "coord_mask", "view_depth", "points")}
        K = np.asarray(f.attrs["K"])
        view_E = np.asarray(f.attrs["view_extrinsic"])
    manifest = shards.read_manifest(out).plain()
    gt_cfg = manifest.get("config", {}).get("render", {}).get("gt", {})
    figures = fidelity.check_row(mesh_for_ref(parse_model_spec(str(path))), row, K, view_E,
                                 fixed_edges=fidelity.fixed_rule(gt_cfg),
                                 coverage_rays=int(gt_cfg.get("coverage_rays", 4)))
    edges = manifest.get("raycast_agreement", {}).get("edge_rays", {}).get("edge_pixels", 0)
    figures["edge_share"] = edges / float((8 + args.views) * args.res * args.res)
    figures["seconds"] = dt
    return figures, ""


def line(name: str, gt: str, figures: dict | None, refusal: str) -> str:
    if figures is None:
        return f"{name:58s} {gt:6s} refused: {refusal}"
    bad = fidelity.failed_targets(figures)
    cells = " ".join(f"{short} {fmt.format(figures[key])}" for key, short, fmt in COLUMNS)
    return (f"{name:58s} {gt:6s} {cells} rays {figures['edge_share']:.3f} {figures['seconds']:4.1f}s "
            + ("ok" if not bad else "MISS " + ",".join(bad)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--spp", type=int, default=RenderConfig.spp)
    ap.add_argument("--sampler", default=RenderConfig.sampler)
    ap.add_argument("--compare", choices=["paper"], default=None, help="also measure this ground-truth method")
    ap.add_argument("--json", type=Path, default=None, help="write every figure to this file")
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    if not args.dir.is_dir():
        print(f"error: {args.dir} is not a folder", file=sys.stderr)
        return 2
    files = fidelity.corpus_meshes(args.dir)
    if not files:
        print(f"error: no mesh files under {args.dir}", file=sys.stderr)
        return 2
    methods = ["dense"] + ([args.compare] if args.compare else [])
    tmp = Path(tempfile.mkdtemp(prefix="fidelity-"))
    results, met, counted, wrong_refusals = [], {m: 0 for m in methods}, 0, []
    print("target: " + ", ".join(f"{k} {op} {b:g}" for k, (op, b) in fidelity.TARGETS.items())
          + "; rays = share of pixels decided by the ray cast")
    try:
        for i, (path, expect) in enumerate(files):
            rel = path.relative_to(args.dir).as_posix()
            for gt in methods:
                figures, refusal = render_and_check(path, tmp / f"m{i}-{gt}", args, gt)
                print(line(rel[-58:], gt, figures, refusal), flush=True)
                results.append({"mesh": rel, "method": gt, "expect": expect, "refusal": refusal or None,
                                "figures": figures})
                if gt != "dense":
                    met[gt] += figures is not None and not fidelity.failed_targets(figures)
                    continue
                if expect.startswith("refuse"):
                    if figures is not None:
                        wrong_refusals.append(f"{rel}: expected to be refused ({expect}), rendered")
                    continue
                counted += 1
                if figures is None:
                    wrong_refusals.append(f"{rel}: refused: {refusal}")
                elif not fidelity.failed_targets(figures):
                    met["dense"] += 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    for w in wrong_refusals:
        print("unexpected:", w)
    for gt in methods:
        print(f"{gt}: {met[gt]} of {counted} meshes meet every target")
    print(f"ratio={met['dense'] / max(counted, 1):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
