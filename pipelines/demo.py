"""``python -m pipelines demo``: the whole method on the built-in procedural shapes.

Steps (each skipped when already done; ``--fresh`` starts over):

1. ``build``: the ``demo`` dataset of the catalogue (procedural, seen and unseen categories).
2. ``coord-good`` / ``coord-bad``: the 2D-3D nets, on all input views per object and on one.
3. ``stage2``: partial views of the train split from the bad net, of the test split from the good net.
4. ``mdcn`` / ``mtdcn``: the completion nets on the stage-2 folder.
5. ``evaluate``: the paper's tables on the test split (S_dt, S_d+t, S_d, P_d); ``oracle``: the
   ground-truth views fused, the ceiling of the method.
6. ``predict``: a few test images through the whole method (PLY + picture + arrays).
7. ``report``: ``OUT/report.md`` with its pictures.

``--size tiny`` runs the same chain on a few models for a few steps (the smoke test).
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.errors import ArgumentParser, int_in, run_command
from datagen.files import atomic_json, atomic_path

from .steps import Step, run_steps

log = logging.getLogger(__name__)


@dataclass
class DemoSize:
    """How big the demo is."""

    dataset: str
    """catalogue entry of the data."""
    coord_epochs: int
    completion_epochs: int
    """epochs of MDCN (and of MTDCN unless ``mtdcn_epochs`` is set)."""
    mtdcn_epochs: int | None = None
    limit: int | None = None
    """at most this many models per category (None: all)."""
    max_steps: int | None = None
    """cap on optimizer steps of every training (smoke runs)."""
    predict_examples: int = 4
    eval_limit: int | None = None
    icp_iterations: int = 50
    """ICP iteration cap of the evaluation (the authors' 1000 costs minutes per method on a CPU)."""
    coord_batch: int = 16
    completion_batch: int = 4
    net_size: dict | None = None
    """``build_net`` size of every net (None: the cpu-small preset fitted to the data)."""
    mask_head: bool = False
    """completion nets with a mask channel (``TrainConfig.mask_head``)."""


SIZES = {
    # MTDCN gives S_d+t its colours only (its geometry is MDCN's), so MDCN gets the larger share
    "demo": DemoSize(dataset="demo", coord_epochs=18, completion_epochs=7, mtdcn_epochs=3, mask_head=True),
    "tiny": DemoSize(dataset="smoke", coord_epochs=20, completion_epochs=60, max_steps=None, predict_examples=2,
                     eval_limit=4, coord_batch=4, completion_batch=2, mask_head=True,
                     net_size={"n_down": 5, "base": 8, "max_channels": 32, "dropout_inner": 1}),
}


def _train(kind: str, data: Path, out: Path, size: DemoSize, epochs: int, batch: int, views: str = "all",
           seed: int = 0, threads: int = 0):
    from recon.train import TrainConfig, train

    cfg = TrainConfig(preset="cpu-small", net_size=size.net_size, epochs=epochs, decay_epochs=max(epochs // 2, 0),
                      batch_size=batch, views=views, seed=seed, device="auto", max_steps=size.max_steps, threads=threads,
                      mask_head=size.mask_head and kind != "coord")
    return train(kind, str(data), str(out), cfg)


def _finished(run: Path) -> bool:
    return (run / "model.ckpt").exists()


def predict_examples(data: Path, runs: list[Path], out: Path, n: int) -> list[Path]:
    """Run the whole method on ``n`` test images (spread over categories); write PLY, PNG and NPZ each."""
    from datagen.export import write_ply
    from recon.data import ModelRows
    from recon.infer import Reconstructor
    from recon.predict import figure

    out.mkdir(parents=True, exist_ok=True)
    rows = ModelRows(str(data), split="test")
    by_cat: dict[str, list[int]] = {}
    for i in range(len(rows)):
        r = rows.read(i, ["category"])
        by_cat.setdefault(str(r["category"]), []).append(i)
    order = []
    while len(order) < n and any(by_cat.values()):
        for c in sorted(by_cat):
            if by_cat[c] and len(order) < n:
                order.append(by_cat[c].pop(0))
    rec = Reconstructor.from_runs([str(r) for r in runs])
    files = []
    for j, i in enumerate(order):
        r = rows[i]
        res = rec.reconstruct(r["rgb"][0], r["mask"][0])
        cloud = res.get("S_d+t", res.get("S_dt", res["P_d"]))
        base = out / f"example_{j}"
        with atomic_path(base.with_suffix(".ply")) as tmp:
            write_ply(tmp, cloud)
        with atomic_path(base.with_suffix(".png")) as tmp:
            figure(res, r["rgb"][0], cloud, "S_d+t" if "S_d+t" in res else "P_d").save(tmp, format="PNG")
        with atomic_path(base.with_suffix(".npz")) as tmp:
            np.savez_compressed(tmp, rgb=r["rgb"][0], mask=r["mask"][0], coord_pred=res["coord"],
                                coord_gt=r["coord"][0].astype(np.float32), part_depth=res["part_depth"],
                                mdcn_depth=res.get("mdcn_depth", np.zeros(0)),
                                mtdcn_texture=res.get("mtdcn_texture", np.zeros(0)),
                                view_depth=r["view_depth"], cloud=cloud, partial=res["P_d"],
                                gt_points=r["points"], key=str(r["key"]), category=str(r["category"]))
        files.append(base)
    atomic_json(out / "examples.json", [{"file": f.name, "key": str(rows[i]["key"]),
                                         "category": str(rows[i]["category"])} for f, i in zip(files, order)],
                indent=1, sort_keys=False)
    return files


#: What a demo folder holds besides ``state.json`` (``--fresh`` deletes a folder holding only these).
DEMO_LAYOUT = ("data", "runs", "stage2", "eval", "oracle", "predict", "report.md", "report_*.png")


def make_steps(out: Path, size: DemoSize, jobs: int, backend: str, threads: int = 0) -> list[Step]:
    from datagen.build import build
    from recon.evaluate import evaluate
    from recon.stage2 import make_stage2

    data, runs, stage2 = out / "data", out / "runs", out / "stage2"
    good, bad, mdcn, mtdcn = runs / "coord_good", runs / "coord_bad", runs / "mdcn", runs / "mtdcn"

    def do_build():
        build(size.dataset, data, jobs=jobs, backend=backend, limit=size.limit)

    def do_stage2():
        make_stage2(str(data), str(good), str(bad), str(stage2), overwrite=True, progress=True)

    def do_eval():
        evaluate(str(data), [str(good), str(mdcn), str(mtdcn)], str(out / "eval"), limit=size.eval_limit,
                 icp_iterations=size.icp_iterations)

    def do_oracle():
        evaluate(str(data), [], str(out / "oracle"), oracle=True, limit=size.eval_limit, filter_ablation=True,
                 icp_iterations=size.icp_iterations)

    def do_report():
        from .report import write_report

        write_report(out)

    return [
        Step("build", f"build the {size.dataset!r} dataset (procedural, seen + unseen categories)", do_build,
             lambda: (data / "manifest.yaml").exists()),
        Step("coord-good", "train the good 2D-3D net (all input views per object)",
             lambda: _train("coord", data, good, size, size.coord_epochs, size.coord_batch, "all", threads=threads),
             lambda: _finished(good)),
        Step("coord-bad", "train the bad 2D-3D net (one input view per object)",
             lambda: _train("coord", data, bad, size, size.coord_epochs, size.coord_batch, "one", seed=1, threads=threads),
             lambda: _finished(bad)),
        Step("stage2", "partial views: train split from the bad net, test split from the good net", do_stage2,
             lambda: (stage2 / "manifest.yaml").exists()),
        Step("mdcn", "train MDCN (depth completion of the 8 views)",
             lambda: _train("mdcn", stage2, mdcn, size, size.completion_epochs, size.completion_batch,
                            threads=threads),
             lambda: _finished(mdcn)),
        Step("mtdcn", "train MTDCN (texture + depth completion)",
             lambda: _train("mtdcn", stage2, mtdcn, size, size.mtdcn_epochs or size.completion_epochs,
                            size.completion_batch,
                            threads=threads),
             lambda: _finished(mtdcn)),
        Step("evaluate", "per-category tables on the test split", do_eval,
             lambda: (out / "eval" / "metrics.json").exists()),
        Step("oracle", "fuse the ground-truth views (the method's ceiling) and the filter ablation", do_oracle,
             lambda: (out / "oracle" / "metrics.json").exists()),
        Step("predict", "a few test images through the whole method",
             lambda: predict_examples(data, [good, mdcn, mtdcn], out / "predict", size.predict_examples),
             lambda: (out / "predict" / "examples.json").exists()),
        Step("report", "write report.md", do_report, lambda: (out / "report.md").exists()),
    ]


def main(argv=None) -> int:
    """Entry point of ``python -m pipelines demo``: expected failures are one line, exit status 2."""
    return run_command(_main, argv)


def _main(argv) -> int:
    p = ArgumentParser(prog="python -m pipelines demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="runs/demo", help="output folder")
    p.add_argument("--fresh", action="store_true",
                   help="delete what an earlier run wrote into the output folder and start over "
                        "(refused when the folder holds anything else)")
    p.add_argument("--size", choices=sorted(SIZES), default="demo", help="demo (the main job) or tiny (smoke test)")
    p.add_argument("--jobs", type=int_in(1, 1024), default=2, help="build workers")
    p.add_argument("--backend", choices=("loky", "dask"), default="loky")
    p.add_argument("--threads", type=int_in(0, 1024), default=0,
                   help="torch CPU threads while training (0: torch's default; 1 helps on a busy machine)")
    p.add_argument("--only", default=None, help="run only this step")
    p.add_argument("--from", dest="start", default=None, help="run from this step on")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    out = Path(args.out)
    size = SIZES[args.size]
    cmd = f"python -m pipelines demo --out {args.out} --size {args.size}"
    state = run_steps(make_steps(out, size, args.jobs, args.backend, args.threads), out, cmd, args.only, args.start,
                      fresh=args.fresh, owned=DEMO_LAYOUT)
    total = sum(s.get("seconds", 0) for s in state["steps"].values())
    print(f"demo done: {out / 'report.md'} ({total:.0f} s of steps, peak memory {state['peak_rss_mb']:.0f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
