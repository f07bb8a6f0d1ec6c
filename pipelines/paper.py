"""``python -m pipelines paper``: the paper's protocol end to end, with the ``paper`` preset.

Tasks (each in its own folder under ``--out``, with the demo's layout: ``data/``,
``runs/coord_good``, ``runs/coord_bad``, ``runs/mdcn``, ``runs/mtdcn``, ``stage2/``,
``eval/``, ``oracle/``, ``report.md``):

* **A, multi-category**: build ``shapenet13`` (80/20 train/test) into ``A/data`` and
  ``shapenet-unseen`` (all test) into ``A/data-unseen``; train the good (every input
  view) and the bad (one view per model) 2D-3D nets, write the stage-2 folder, train
  MDCN and MTDCN; evaluate on the 13 seen categories (``A/eval``) and the 6 unseen
  ones (``A/eval-unseen``), plus the oracle of both.
* **B, single category**: ``shapenet-chair`` and the same chain.
* **C, Pix3D** (with ``--pix3d``): build ``pix3d`` and evaluate task A's nets on its
  seen (chair, sofa, table) and unseen categories. The input views are Pix3D's real
  photographs (cropped to their masks, padded and resized: datagen.pix3d), with
  ground truth aligned to each photo from Pix3D's pose; the evaluation gives
  Table 3's layout (1,024 and 40,000 ground-truth points, before and after ICP)
  and the 2D-3D net's coordinate error on the photos.

``OUT/paper.md`` puts our figures beside the paper's published ones (the tables
of :data:`PAPER_TABLES`, transcribed from the paper). Each task folder is made by
the chain the demo runs too (:func:`pipelines.task.task_steps`; the list of every
step: :func:`make_steps`); ``--only STEP`` runs one, ``--from STEP`` starts there;
rerunning the same command resumes (builds and trainings resume by themselves,
finished steps are skipped). ``--dry-run`` prints the plan: the
datasets with their model counts from the real source listing, the sizes on disk
and the time of every step on this machine, extrapolated from measuring a few
renders and training steps (:func:`make_plan`).
"""

from __future__ import annotations

import json
import logging
import math
import shlex
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from common.errors import ArgumentParser, run_command, setup_logging
from common.files import atomic_json, atomic_write, check_folder, check_writable
from common.options import add_options, from_args, option
from datagen.settings import backend_option, jobs_option, limit_option, scheduler_option
from recon.device import device_option

from .steps import Step, check_steps, run_steps
from .task import Build, Dataset, Measured, Task, resolve_device, task_steps

log = logging.getLogger(__name__)

# ----------------------------------------------------------------------------
# the paper's published figures (Chamfer distance x 100; a cell is (CD, CD after ICP),
# None where the paper gives no figure)

#: Table ``tab:one-category`` ("CD on single-category task"), ShapeNet chairs.
PAPER_SINGLE_CATEGORY = {
    "3D CNN (vol. loss only)": 4.49,
    "PTN (proj. loss only)": 4.35,
    "PTN (vol. & proj. loss)": 4.43,
    "Tatarchenko et al.": 5.40,
    "Lin et al.": 3.53,
    "Ours-S_dt": 3.68,
    "Ours-S_d+t": 3.04,
}

#: Table ``tab:shapenet-seen`` ("Average CD of multiple-seen-category experiments on ShapeNet").
PAPER_SHAPENET_SEEN = {
    "methods": ("3D-R2N2", "PSGN", "3D-LMNet", "Ours-S_dt", "Ours-S_d+t"),
    "rows": {
        "airplane": ((None, 4.79), (None, 2.79), (6.16, 2.26), (3.70, 3.37), (4.19, 3.66)),
        "bench": ((None, 4.93), (None, 3.80), (5.79, 3.72), (4.27, 3.83), (3.40, 3.10)),
        "cabinet": ((None, 4.04), (None, 4.91), (6.98, 4.46), (6.77, 5.89), (4.88, 4.50)),
        "car": ((None, 4.81), (None, 3.85), (3.17, 2.91), (2.93, 2.95), (2.90, 2.90)),
        "chair": ((None, 4.93), (None, 4.24), (7.08, 3.74), (4.47, 4.12), (3.59, 3.22)),
        "display": ((None, 5.04), (None, 4.25), (7.89, 3.72), (5.55, 4.94), (4.71, 3.85)),
        "lamp": ((None, 13.03), (None, 4.56), (11.36, 4.57), (8.06, 7.13), (6.18, 5.65)),
        "loudspeaker": ((None, 6.69), (None, 6.00), (7.95, 5.46), (9.53, 8.28), (6.39, 5.74)),
        "rifle": ((None, 6.64), (None, 2.67), (4.46, 2.55), (5.31, 4.28), (5.44, 4.30)),
        "sofa": ((None, 5.50), (None, 5.38), (6.06, 4.44), (4.43, 3.93), (4.07, 3.57)),
        "table": ((None, 5.26), (None, 4.10), (6.65, 3.84), (4.59, 4.26), (3.27, 3.14)),
        "telephone": ((None, 4.61), (None, 3.50), (3.91, 3.10), (4.98, 4.72), (3.16, 2.90)),
        "vessel": ((None, 6.82), (None, 3.59), (6.30, 3.81), (4.13, 3.85), (3.79, 3.52)),
        "mean": ((None, 5.93), (None, 4.13), (6.14, 3.59), (4.68, 4.26), (3.91, 3.56)),
    },
}

#: Table ``tab:shapenet-unseen`` ("Average CD of multiple-unseen-category experiments on ShapeNet").
PAPER_SHAPENET_UNSEEN = {
    "methods": ("3D-LMNet", "Ours-S_dt", "Ours-S_d+t"),
    "rows": {
        "bed": ((13.56, 7.13), (12.82, 8.43), (11.46, 6.51)),
        "bookshelf": ((7.47, 4.68), (8.99, 7.96), (5.63, 4.89)),
        "guitar": ((8.19, 6.40), (7.07, 7.29), (5.96, 6.33)),
        "laptop": ((19.42, 5.21), (9.76, 7.58), (7.08, 5.67)),
        "motorcycle": ((7.00, 5.91), (7.32, 6.75), (7.03, 5.79)),
        "train": ((6.59, 4.07), (9.16, 4.38), (9.54, 3.93)),
        "mean": ((10.37, 5.57), (9.19, 7.06), (7.79, 5.52)),
    },
}

#: Table ``tab:pix3d-seen-unseen`` ("Average CD on both seen and unseen category on Pix3D dataset");
#: 1024 ground-truth points per model. Unseen categories are starred in the paper.
PAPER_PIX3D = {
    "methods": ("PSGN", "3D-LMNet", "OptMVS", "Ours-S_dt", "Ours-S_d+t"),
    "seen": {
        "chair": ((None, 8.98), (9.50, 5.46), (8.86, 7.23), (8.35, 7.40), (7.28, 6.05)),
        "sofa": ((None, 7.27), (7.82, 6.54), (8.25, 8.00), (8.54, 7.18), (8.41, 6.83)),
        "table": ((None, 8.84), (13.57, 7.62), (9.09, 8.88), (9.52, 9.06), (8.53, 7.97)),
        "mean": ((None, 8.55), (9.73, 6.04), (8.75, 7.67), (8.54, 7.55), (7.74, 6.53)),
    },
    "unseen": {
        "bed": ((None, 9.23), (13.11, 9.02), (12.69, 9.01), (10.91, 8.41), (11.04, 8.19)),
        "bookcase": ((None, 8.24), (8.32, 6.64), (8.10, 8.35), (10.38, 9.72), (8.99, 8.44)),
        "desk": ((None, 8.40), (11.75, 7.72), (9.01, 8.50), (8.64, 8.16), (7.64, 7.18)),
        "misc": ((None, 9.84), (13.45, 11.34), (13.82, 12.36), (12.58, 11.03), (11.48, 9.30)),
        "tool": ((None, 11.20), (13.64, 9.09), (14.98, 11.27), (13.27, 11.70), (12.18, 9.02)),
        "wardrobe": ((None, 7.84), (9.46, 6.96), (6.96, 7.26), (9.15, 8.80), (8.33, 8.26)),
        "mean": ((None, 8.81), (11.67, 8.22), (10.48, 8.83), (10.19, 8.86), (9.57, 8.07)),
    },
}

#: Table ``tab:contribution`` ("Mean CD of partial shape P_d and completed shape S_d+t to ground
#: truth"): (P_d, Ours-S_d+t) per category of the multi-category task, its mean, and the
#: single-category (chair) task on the last line of the paper's table.
PAPER_CONTRIBUTION = {
    "multi": {
        "airplane": (10.53, 4.19), "bench": (7.85, 3.40), "cabinet": (19.07, 4.88), "car": (11.14, 2.90),
        "chair": (8.69, 3.59), "display": (12.43, 4.71), "lamp": (11.95, 6.18),
        "loudspeaker": (20.26, 6.39), "rifle": (9.47, 5.44), "sofa": (10.86, 4.07), "table": (8.83, 3.27),
        "telephone": (9.83, 3.16), "vessel": (9.08, 3.79), "mean": (10.58, 3.91),
    },
    "single": {"chair": (9.04, 3.04)},
}

#: Table ``tab:icp_imp`` ("Relative CD improvements after ICP"), (S-seen, S-unseen, P-seen, P-unseen).
PAPER_ICP_IMPROVEMENT = {"3D-LMNet": (0.42, 0.46, 0.38, 0.30), "Ours-S_d+t": (0.09, 0.29, 0.16, 0.16)}

PAPER_TABLES = {
    "tab:one-category": PAPER_SINGLE_CATEGORY,
    "tab:shapenet-seen": PAPER_SHAPENET_SEEN,
    "tab:shapenet-unseen": PAPER_SHAPENET_UNSEEN,
    "tab:pix3d-seen-unseen": PAPER_PIX3D,
    "tab:contribution": PAPER_CONTRIBUTION,
    "tab:icp_imp": PAPER_ICP_IMPROVEMENT,
}

PIX3D_NOTE = ("Pix3D: the input views are Pix3D's real photographs (truncated and occluded ones dropped), "
              "cropped to their masks with a margin, padded to a square and resized, background black; "
              "Chamfer distances against 1,024 points of each model (Table 3's protocol) and 40,000 "
              "(the supplementary's); the 2D-3D net's coordinate error is measured against object "
              "coordinates aligned to each photo from Pix3D's pose.")

# ----------------------------------------------------------------------------
# configuration and the step list


@dataclass
class PaperConfig:
    """Settings of one ``python -m pipelines paper`` run (each field but ``preset`` is an option)."""

    shapenet: str = option(help="ShapeNetCore root (v1 or v2 layout)")
    out: str = option(help="output folder (A/, B/, C/, paper.md, state.json)")
    pix3d: str | None = option(None, default_text="no task C", help="Pix3D root (holding pix3d.json): adds task C")
    jobs: int = jobs_option(help="parallel render workers of the builds")
    backend: str = backend_option(help="how the build workers run: joblib's loky or Dask")
    scheduler: str | None = scheduler_option(help="address of a dask.distributed scheduler (with --backend dask)")
    limit: int | None = limit_option(
        help="at most N models per category in every build (a stable subset), for trial runs")
    epochs: int | None = option(None, range=(1, 10**6), unit="epochs", default_text="the preset's; 1 with --tiny",
                                help="override the preset's epochs (the LR then decays over the second half), "
                                     "for trial runs")
    device: str = device_option("auto", help="training / evaluation device")
    preset: str = option("paper", cli=False, help="training preset")
    # renders with TINY_RENDER, nets of TINY_NET: the whole chain in about a minute on a CPU
    tiny: bool = option(False, help="smoke settings: 32 x 32 renders, tiny nets, 1 epoch unless --epochs "
                                    "(checks the chain; figures mean nothing)")


@dataclass
class PaperRun:
    """What one ``python -m pipelines paper`` command does with its folder (options besides :class:`PaperConfig`)."""

    fresh: bool = option(False, help="delete what an earlier run wrote into --out and start over "
                                     "(refused when the folder holds anything else)")
    dry_run: bool = option(False, help="print the plan with measured estimates; build nothing")


@dataclass
class StepChoice:
    """Which steps one ``python -m pipelines paper`` command runs."""

    only: str | None = option(None, metavar="STEP", default_text="every step", help="run only this step")
    start: str | None = option(None, flag="--from", metavar="STEP", default_text="the first step",
                               help="start at this step")
    list: bool = option(False, help="list the steps and exit")


TASK_TITLES = {"A": "multi-category (ShapeNet 13 seen + 6 unseen)", "B": "single category (ShapeNet chairs)",
               "C": "Pix3D (task A's nets)"}

#: Example predictions per task.
EXAMPLES = 4


def _epochs(cfg: PaperConfig) -> int | None:
    return cfg.epochs if cfg.epochs is not None else (1 if cfg.tiny else None)


def _train_config(cfg: PaperConfig, views: str, kind: str = "coord"):
    from recon.train.config import TrainConfig

    epochs = _epochs(cfg)
    batch = lr = None
    if cfg.tiny and cfg.epochs is None and kind in ("mdcn", "mtdcn"):
        # the tiny completion nets need a few dozen steps before their depth leaves the
        # empty range (an untrained net's output decodes to an impossible depth)
        epochs, batch, lr = 80, 2, 2e-3
    decay = None if epochs is None else epochs // 2
    return TrainConfig(preset=cfg.preset, views=views, device=cfg.device, epochs=epochs, decay_epochs=decay,
                       batch_size=batch, lr=lr, net_size=dict(TINY_NET) if cfg.tiny else None)


def _entry(dataset: str, tiny: bool) -> dict:
    """The catalogue entry of ``dataset`` (with :data:`TINY_RENDER` settings when ``tiny``)."""
    from datagen.sources import catalogue_entry

    entry = catalogue_entry(dataset)
    if tiny:
        render = dict(entry.get("render") or {})
        render.update(TINY_RENDER, views=min(int(render.get("views", 8)), TINY_RENDER["views"]))
        entry = {**entry, "render": render}
    return entry


def paper_tasks(cfg: PaperConfig) -> list[Task]:
    """The protocol's tasks: A and B (each trains its nets), C with ``cfg.pix3d`` (task A's nets on Pix3D)."""
    root = Path(cfg.out)

    def task(label, datasets, **kw):
        def extra():
            lines = comparison_markdown(root, tasks=(label,))
            if label == "C":
                lines = [f"The nets evaluated here are task A's (`{root / 'A' / 'runs'}`, see `A/report.md`).", ""] \
                    + lines
            return lines

        return Task(root=root, folder=label, label=label, jobs=cfg.jobs, backend=cfg.backend,
                    scheduler=cfg.scheduler, limit=cfg.limit, device=cfg.device, n_examples=EXAMPLES,
                    report_title=f"Task {label}: {TASK_TITLES[label]}", report_extra=extra, report_always=True,
                    datasets=[Dataset(sub, name, root_, kind, _entry(name, cfg.tiny))
                              for sub, name, root_, kind in datasets], **kw)

    def train_config(kind, views, role):
        return _train_config(cfg, views, kind)

    shapenet = cfg.shapenet
    tasks = [task("A", [("data", "shapenet13", shapenet, "shapenet"),
                        ("data-unseen", "shapenet-unseen", shapenet, "shapenet")], train_config=train_config),
             task("B", [("data", "shapenet-chair", shapenet, "shapenet")], train_config=train_config)]
    if cfg.pix3d is not None:
        tasks.append(task("C", [("data", "pix3d", cfg.pix3d, "pix3d")], nets_from="A", help={
            "evaluate": "evaluate task A's nets on the Pix3D photographs (Table 3: 1,024 and 40,000 GT points, "
                        "before/after ICP; 2D-3D coordinate error)",
            "oracle": "oracle (ground-truth views) on Pix3D"}))
    return tasks


@dataclass(kw_only=True)
class Tables(Step):
    """``paper.md``: our figures beside the paper's, for every task with a report."""

    out: Path

    def run(self):
        path = self.out / "paper.md"
        atomic_write(path, "\n".join(["# The paper's protocol", "", f"Output folder `{self.out.resolve()}`; per task: "
                                      + ", ".join(f"`{t}/report.md` ({TASK_TITLES[t]})" for t in "ABC"
                                                  if (self.out / t / "report.md").is_file()) + ".", ""]
                                     + comparison_markdown(self.out)) + "\n")
        print(f"    wrote {path}", flush=True)

    def done(self) -> bool:
        return False  # always rewritten


def make_steps(cfg: PaperConfig) -> list[Step]:
    """The protocol as one list of steps: every task's (:func:`pipelines.task.task_steps`, named
    build-A, train-coord-good-A, ...), then ``tables``."""
    steps = [s for t in paper_tasks(cfg) for s in task_steps(t)]
    return steps + [Tables(name="tables", help="write paper.md: our figures beside the paper's", task="-",
                           out=Path(cfg.out))]


# ----------------------------------------------------------------------------
# our figures beside the paper's


def _paper_cell(c) -> str:
    cd, icp = c
    if cd is None and icp is None:
        return "–"
    if cd is None:
        return f"({icp:.2f})"
    return f"{cd:.2f}" if icp is None else f"{cd:.2f} ({icp:.2f})"


def _our_cell(fig) -> str:
    from .report import _cd_cell

    return _cd_cell(fig) if fig else "–"


def _our_figs(groups: dict, group: str, cat: str, method: str):
    g = groups.get(group) or {}
    figs = g.get("mean") if cat == "mean" else (g.get("categories") or {}).get(cat)
    return (figs or {}).get(method)


def _compare(paper_rows: dict, methods: tuple, keep: tuple, groups: dict, group: str,
             extra_cats: bool = True) -> list[str]:
    """Rows: the paper's categories (+ ours not in the paper), mean last; paper's columns in ``keep``, then ours."""
    from common.tables import markdown_table

    idx = [methods.index(m) for m in keep]
    cats = [c for c in paper_rows if c != "mean"]
    if extra_cats:
        cats += sorted(set((groups.get(group) or {}).get("categories") or {}) - set(cats))
    rows = []
    for c in cats + ["mean"]:
        paper = paper_rows.get(c)
        row = ["**mean**" if c == "mean" else c]
        row += [_paper_cell(paper[i]) if paper else "–" for i in idx]
        row += [_our_cell(_our_figs(groups, group, c, m)) for m in ("S_dt", "S_d+t")]
        rows.append(row)
    head = ["category"] + [f"paper {methods[i]}" for i in idx] + ["ours S_dt", "ours S_d+t"]
    return markdown_table(head, rows)


def comparison_markdown(out, tasks=("A", "B", "C")) -> list[str]:
    """Markdown of our evaluation tables beside the paper's (:data:`PAPER_TABLES`), for ``tasks``.

    Cells are "CD (CD after ICP)", CD x 100; "–" where a figure does not exist (not in
    the paper, or not evaluated yet).
    """
    from common.tables import markdown_table

    from .report import _f, _ratio, _read_json, load_evaluations

    out = Path(out)
    lines = ["## Our figures beside the paper's", "",
             "Chamfer distance x 100 (after ICP in brackets). Our mean is over the categories we evaluated; "
             "'–': no figure (not in the paper, or not evaluated yet).", ""]
    if "A" in tasks:
        seen, _, f1 = load_evaluations(out / "A", ("eval",))
        unseen, _, f2 = load_evaluations(out / "A", ("eval-unseen",))
        lines += ["### Task A, seen categories (paper: Table tab:shapenet-seen)", ""]
        lines += _compare(PAPER_SHAPENET_SEEN["rows"], PAPER_SHAPENET_SEEN["methods"],
                          ("3D-LMNet", "Ours-S_dt", "Ours-S_d+t"), seen, "seen")
        lines += ["### Task A, unseen categories (paper: Table tab:shapenet-unseen)", ""]
        lines += _compare(PAPER_SHAPENET_UNSEEN["rows"], PAPER_SHAPENET_UNSEEN["methods"],
                          ("3D-LMNet", "Ours-S_dt", "Ours-S_d+t"), unseen, "unseen")
    if "B" in tasks or "A" in tasks:
        single, _, _ = load_evaluations(out / "B", ("eval",))
        seen = load_evaluations(out / "A", ("eval",))[0]
        lines += ["### P_d against S_d+t (paper: Table tab:contribution), CD without ICP", ""]
        rows = []
        if "A" in tasks:
            for c, (pd, sdt) in PAPER_CONTRIBUTION["multi"].items():
                o_pd = (_our_figs(seen, "seen", c, "P_d") or {}).get("cd")
                o_s = (_our_figs(seen, "seen", c, "S_d+t") or {}).get("cd")
                rows.append([("**mean**" if c == "mean" else c), f"{pd:.2f}", f"{sdt:.2f}",
                             "–" if o_pd is None else _f(o_pd), "–" if o_s is None else _f(o_s),
                             "–" if _ratio(o_pd, o_s) is None else _f(_ratio(o_pd, o_s))])
        if "B" in tasks:
            pd, sdt = PAPER_CONTRIBUTION["single"]["chair"]
            o_pd = (_our_figs(single, "seen", "mean", "P_d") or {}).get("cd")
            o_s = (_our_figs(single, "seen", "mean", "S_d+t") or {}).get("cd")
            rows.append(["chair (single-category task)", f"{pd:.2f}", f"{sdt:.2f}",
                         "–" if o_pd is None else _f(o_pd), "–" if o_s is None else _f(o_s),
                         "–" if _ratio(o_pd, o_s) is None else _f(_ratio(o_pd, o_s))])
        lines += markdown_table(["category", "paper P_d", "paper S_d+t", "ours P_d", "ours S_d+t", "ours P_d / S_d+t"],
                        rows)
    if "B" in tasks:
        single, _, _ = load_evaluations(out / "B", ("eval",))
        lines += ["### Task B, single category: chairs (paper: Table tab:one-category), CD without ICP", ""]
        rows = [[m, f"{v:.2f}"] for m, v in PAPER_SINGLE_CATEGORY.items()]
        for m in ("S_dt", "S_d+t"):
            rows.append([f"**ours {m}**", _our_cell(_our_figs(single, "seen", "mean", m))])
        lines += markdown_table(["method", "CD"], rows)
    if "C" in tasks:
        pix, _, _ = load_evaluations(out / "C", ("eval",))
        js, _ = _read_json(out / "C" / "eval" / "metrics.json")
        by_gt = (js or {}).get("groups_by_gt") or {} if isinstance(js, dict) else {}
        pix = by_gt.get("points_1024") or pix  # the paper's Table 3 counts 1,024 ground-truth points
        lines += ["### Task C, Pix3D (paper: Table tab:pix3d-seen-unseen, 1,024 GT points)", "", PIX3D_NOTE, ""]
        for g in ("seen", "unseen"):
            lines += [f"{g.capitalize()} categories:", ""]
            lines += _compare(PAPER_PIX3D[g], PAPER_PIX3D["methods"], ("3D-LMNet", "Ours-S_dt", "Ours-S_d+t"),
                              pix, g)
    if "A" in tasks or "C" in tasks:
        rows = []
        groups = {"S-seen": (out / "A", "eval", "seen"), "S-unseen": (out / "A", "eval-unseen", "unseen"),
                  "P-seen": (out / "C", "eval", "seen"), "P-unseen": (out / "C", "eval", "unseen")}
        ours = []
        for folder, d, g in groups.values():
            fig = _our_figs(load_evaluations(folder, (d,))[0], g, "mean", "S_d+t") or {}
            r = _ratio(None if fig.get("cd") is None or fig.get("cd_icp") is None else fig["cd"] - fig["cd_icp"],
                       fig.get("cd"))
            ours.append("–" if r is None else _f(r))
        for m, vals in PAPER_ICP_IMPROVEMENT.items():
            rows.append([f"paper {m}"] + [f"{v:.2f}" for v in vals])
        rows.append(["ours S_d+t"] + ours)
        lines += ["### Relative CD improvement after ICP, (CD - CD_ICP) / CD of the means "
                  "(paper: Table tab:icp_imp)", ""]
        lines += markdown_table(["method"] + list(groups), rows)
    return lines


# ----------------------------------------------------------------------------
# the dry run: counts, sizes and times measured on this machine

#: render settings of the ``--tiny`` smoke run and its dry run (tests; not the datasets' settings)
TINY_RENDER = {"resolution": 32, "views": 2, "spp": 4, "points": 2000}
#: net size of the ``--tiny`` smoke run
TINY_NET = {"n_down": 3, "base": 4, "max_channels": 16, "dropout_inner": 1}


def _refs_to_measure(refs, n: int):
    """Up to ``n`` refs from different categories first (the first ref of each), then the rest."""
    firsts, rest, seen = [], [], set()
    for r in refs:
        (rest if r.category in seen else firsts).append(r)
        seen.add(r.category)
    return (firsts + rest)[: max(n * 3, n)]


def measure_render(refs, render: dict, build_seed: int, n: int = 2) -> dict:
    """Render ``n`` models of ``refs`` with ``render`` settings; time them and measure their shard bytes.

    Returns ``seconds_per_model``, ``bytes_per_model`` (gzip shard as the build writes),
    ``stage2_bytes_per_row`` (a shard of the ground-truth views twice, as a stage-2 row holds),
    ``keys`` (the models rendered), ``failures`` and ``row`` (the first rendered row, for the
    fusion and metric timings).
    """
    from datagen import shards
    from datagen.build import empty_shapes, render_rows
    from datagen.render import RenderConfig

    cfg = RenderConfig.from_dict(render)
    done, failures, seconds = [], [], 0.0
    for ref in _refs_to_measure(refs, n):
        if len(done) >= n:
            break
        t = time.perf_counter()
        rows, kept, fail, _ = render_rows([ref], cfg, build_seed)
        dt = time.perf_counter() - t
        failures += fail
        if rows:
            seconds += dt
            done.append((ref, rows[0]))
    if not done:
        raise RuntimeError(f"no model of the source could be rendered for the measurement: {failures[:3]}")
    with tempfile.TemporaryDirectory() as tmp:
        cols = shards.stack_rows([r for _, r in done], [f.key for f, _ in done], [f.category for f, _ in done],
                                 [f.split for f, _ in done], empty_shapes(cfg))
        info = shards.write_shard(Path(tmp) / shards.shard_name(0), cols)
        s2 = {"key": cols["key"], "category": cols["category"], "split": cols["split"],
              "part_depth": cols["view_depth"], "part_texture": cols["view_texture"],
              "view_depth": cols["view_depth"], "view_texture": cols["view_texture"]}
        info2 = shards.write_shard(Path(tmp) / shards.shard_name(1), s2)
    return {"seconds_per_model": seconds / len(done), "bytes_per_model": info["bytes"] / len(done),
            "stage2_bytes_per_row": info2["bytes"] / len(done), "keys": [f.key for f, _ in done],
            "failures": [list(f) for f in failures], "row": done[0][1]}


def measure_nets(size: dict, resolution: int, device: str = "cpu", steps: int = 2, batch: dict | None = None) -> dict:
    """Time training steps and forward passes of the three nets at ``size`` and ``resolution``.

    A training step is forward, L1 loss against a random target, backward and an Adam
    step, on a batch of ``batch[kind]`` items (coord: images; mdcn / mtdcn: sets of
    8 views); one warm-up step, then the mean of ``steps``.

    Returns ``{kind: {"train_seconds_per_item", "forward_seconds_per_item", "parameters",
    "batch"}}``.
    """
    import torch

    from recon.nets import build_net, count_parameters

    batch = batch or {"coord": 2, "mdcn": 1, "mtdcn": 1}
    dev = torch.device(device)
    out = {}

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize()

    for kind in ("coord", "mdcn", "mtdcn"):
        b = int(batch[kind])
        net = build_net(kind, **size).to(dev)
        opt = torch.optim.Adam(net.parameters(), lr=1e-4, betas=(0.5, 0.999))
        shape = (b, 3, resolution, resolution) if kind == "coord" else \
            (b, 8, 1 if kind == "mdcn" else 4, resolution, resolution)
        x = torch.rand(shape, device=dev) * 2 - 1
        y = torch.rand(shape, device=dev) * 2 - 1
        times = []
        net.train()
        for i in range(steps + 1):
            sync()
            t = time.perf_counter()
            loss = (net(x) - y).abs().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sync()
            if i:
                times.append(time.perf_counter() - t)
        net.eval()
        with torch.no_grad():
            net(x)
            sync()
            t = time.perf_counter()
            net(x)
            sync()
            fwd = time.perf_counter() - t
        out[kind] = {"train_seconds_per_item": float(np.mean(times)) / b, "forward_seconds_per_item": fwd / b,
                     "parameters": int(count_parameters(net)), "batch": b}
        del net, opt
    return out


def measure_method(row: dict, repeats: int = 1) -> dict:
    """Time the per-model evaluation work on one rendered row: the joint projection of the
    partial cloud of input view 0 into the 8 views (``projection_seconds``), the fusion of 8
    views (``fusion_seconds``, on the ground-truth views) and one cloud's metrics with ICP
    (``metric_seconds``)."""
    import torch

    from common import camera
    from recon.ops import geometry, metrics
    from recon.ops.fusion import FusionConfig
    from recon.inference.reconstructor import fusion_for_resolution, oracle

    res = int(row["view_depth"].shape[-1])
    K = camera.intrinsics(res)
    E = camera.fixed_views()
    coord = torch.from_numpy(row["coord"][0].astype(np.float32)).permute(2, 0, 1)[None]
    rgb = torch.from_numpy(np.ascontiguousarray(row["rgb"][0])).permute(2, 0, 1)[None]
    mask = torch.from_numpy(np.asarray(row["mask"][0], bool))[None]
    t = time.perf_counter()
    for _ in range(repeats):
        pts, cols, valid = geometry.joint_texture_shape_mapping(coord, rgb, mask)
        geometry.joint_projection(pts, cols, K, E, res, res, U=5, valid=valid)
    t_proj = (time.perf_counter() - t) / repeats
    cfg = fusion_for_resolution(FusionConfig(), res)
    t = time.perf_counter()
    for _ in range(repeats):
        cloud = oracle(row["view_depth"], row["view_texture"], K, E, cfg)
    t_fuse = (time.perf_counter() - t) / repeats
    t = time.perf_counter()
    for _ in range(repeats):
        metrics.evaluate_cloud(cloud, row["points"], icp=True)
    t_metric = (time.perf_counter() - t) / repeats
    return {"projection_seconds": t_proj, "fusion_seconds": t_fuse, "metric_seconds": t_metric,
            "fused_points": int(len(cloud))}


def _counts_of(refs) -> dict:
    from datagen.sources import summarise

    return {c: {s: int(n) for s, n in d.items() if n} for c, d in summarise(refs).items()}


def plan_datasets(cfg: PaperConfig, steps: list[Step] | None = None) -> dict:
    """The builds of a run (the :class:`pipelines.task.Build` steps of ``steps``, default
    :func:`make_steps`) from the real source listings, measuring nothing.

    Returns ``{folder: (info, render settings, build seed, refs)}`` where ``info`` has
    ``name``, ``source``, ``source_type``, ``counts`` ({category: {split: n}}, zero
    counts left out), ``n_models``, ``n_train``, ``n_test``, ``views``, ``resolution``,
    ``seen`` and ``unseen`` (the catalogue's categories).
    """
    from datagen.build import plan as build_plan

    out = {}
    root = Path(cfg.out)
    for step in steps or make_steps(cfg):
        if not isinstance(step, Build):
            continue
        render, seed, _, refs = build_plan(step.entry, step.source_root, cfg.limit)
        counts = _counts_of(refs)
        cats = step.entry.get("categories") or {}
        info = {"name": step.dataset, "source": str(step.source_root), "source_type": step.source_type,
                "counts": counts, "n_models": len(refs), "n_train": sum(c.get("train", 0) for c in counts.values()),
                "n_test": sum(c.get("test", 0) for c in counts.values()),
                "views": int(render["views"]), "resolution": int(render["resolution"]),
                "seen": list(cats.get("seen") or []), "unseen": list(cats.get("unseen") or [])}
        out[step.out.relative_to(root).as_posix()] = (info, render, seed, refs)
    return out


def make_plan(cfg: PaperConfig, render_models: int = 2, train_steps: int = 2) -> dict:
    """The plan of a run: datasets, steps, sizes and times, measured on this machine.

    Args:
        cfg: the run's settings (sources, --limit, --jobs, --epochs, device). Measured with
            the datasets' render settings and the preset's net size at the data resolution,
            or, with ``cfg.tiny``, the tiny settings of the smoke run (:data:`TINY_RENDER`,
            :data:`TINY_NET`: seconds, for tests).
        render_models: models rendered per source. train_steps: timed training steps per net.

    Returns plain data (what ``plan.json`` holds): ``settings``, ``measure``, ``device``,
    ``datasets`` ({folder: name, counts {category: {split: n}}, n_models, n_train, n_test,
    bytes, build_seconds, measured}), ``nets``, ``method``, ``steps`` ([{name, task,
    help, items, seconds, bytes, note}]: each step's :meth:`~pipelines.steps.Step.estimate`),
    ``total_seconds``, ``total_bytes``.
    """
    from recon.nets import NET_SIZES
    from recon.train.config import PRESETS

    measure = "tiny" if cfg.tiny else "full"
    steps = make_steps(cfg)
    device = resolve_device(cfg.device)
    preset = PRESETS[cfg.preset]
    epochs = _epochs(cfg) or preset["epochs"]

    listed = plan_datasets(cfg, steps)
    datasets: dict[str, dict] = {}
    rendered: dict[str, dict] = {}
    resolution = None
    for folder, (d, render, seed, refs) in listed.items():
        resolution = resolution or int(render["resolution"])
        mkey = d["source_type"] + json.dumps(render, sort_keys=True)
        if refs and mkey not in rendered:
            print(f"measuring: rendering {render_models} {d['source_type']} models at "
                  f"{render['resolution']} x {render['resolution']}, {render['views']} views, "
                  f"{render['spp']} spp ...", flush=True)
            rendered[mkey] = measure_render(refs, render, seed, render_models)
        m = rendered.get(mkey)
        d["seconds_per_model"] = m["seconds_per_model"] if m else 0.0
        d["bytes_per_model"] = m["bytes_per_model"] if m else 0.0
        d["stage2_bytes_per_row"] = m["stage2_bytes_per_row"] if m else 0.0
        d["measured_on"] = m["keys"] if m else []
        d["bytes"] = d["bytes_per_model"] * len(refs)
        d["build_seconds"] = d["seconds_per_model"] * len(refs) / max(1, int(cfg.jobs))
        datasets[folder] = d
    if not rendered:
        raise RuntimeError("the sources list no models at all: check --shapenet / --pix3d")

    size = dict(TINY_NET) if measure == "tiny" else dict(NET_SIZES[cfg.preset])
    print(f"measuring: {train_steps} training steps of each net ({size}) at {resolution} x {resolution} "
          f"on {device} ...", flush=True)
    nets = measure_nets(size, int(resolution), device, steps=train_steps)
    method = measure_method(next(iter(rendered.values()))["row"])
    measured = Measured(root=Path(cfg.out), datasets=datasets, nets=nets, method=method, epochs=epochs)
    steps = [{"name": s.name, "task": s.task, "help": s.help, **asdict(s.estimate(measured))} for s in steps]
    return {
        "settings": asdict(cfg), "measure": measure, "device": device, "epochs": epochs,
        "datasets": datasets, "nets": nets, "net_size": size, "method": method,
        "steps": steps, "total_seconds": float(sum(s["seconds"] for s in steps)),
        "total_bytes": float(sum(s["bytes"] for s in steps)),
    }


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    if s < 120:
        return f"{s:.0f} s"
    if s < 2 * 3600:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


def _size(b: float) -> str:
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= f:
            return f"{b / f:.1f} {unit}"
    return f"{b:.0f} B"


def format_plan(plan: dict) -> str:
    """The plan as text: dataset tables, the step table with estimates, the totals."""
    lines = [f"Plan of `python -m pipelines paper` (preset {plan['settings']['preset']}, {plan['epochs']} epochs, "
             f"device {plan['device']})", ""]
    if plan["measure"] == "tiny":
        lines += ["NOTE: tiny smoke settings (--tiny); the times and sizes below say nothing about a real "
                  "run of the paper's settings.", ""]
    for folder, d in plan["datasets"].items():
        lines.append(f"dataset {folder}: {d['name']} from {d['source']}: {d['n_models']} models, "
                     f"{d['views']} views at {d['resolution']} x {d['resolution']}, "
                     f"{_size(d['bytes_per_model'])} and {d['seconds_per_model']:.1f} s per model "
                     f"(measured on {len(d['measured_on'])} models)")
        splits = ["train", "val", "test"]
        lines.append(f"  {'category':14s} {'group':7s} " + " ".join(f"{s:>6s}" for s in splits))
        for c, cnt in d["counts"].items():
            g = "seen" if c in d["seen"] else "unseen" if c in d["unseen"] else ""
            lines.append(f"  {c:14s} {g:7s} " + " ".join(f"{cnt.get(s, 0):6d}" for s in splits))
        missing = [c for c in d["seen"] + d["unseen"] if c not in d["counts"]]
        if missing:
            lines.append(f"  not in the source: {', '.join(missing)}")
        if d["name"] == "pix3d":
            lines.append(f"  {PIX3D_NOTE}")
        lines.append("")
    lines.append(f"{'step':22s} {'items':>8s} {'time':>10s} {'disk':>10s}  how")
    for s in plan["steps"]:
        lines.append(f"{s['name']:22s} {s['items']:8d} {_hms(s['seconds']):>10s} {_size(s['bytes']):>10s}  "
                     f"{s['note']}")
    lines += ["", f"total: {_hms(plan['total_seconds'])} on this machine ({plan['device']}), "
                  f"{_size(plan['total_bytes'])} on disk",
              "Times are extrapolated from the measurements (models x time per model; items x epochs x time per "
              "item at the measured batch size); a GPU with bigger batches is faster per item."]
    return "\n".join(lines)


# ----------------------------------------------------------------------------
# command line


#: What a paper folder holds besides ``state.json`` (``--fresh`` deletes a folder holding only these).
PAPER_LAYOUT = ("A", "B", "C", "paper.md", "plan.json")


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="python -m pipelines paper", description=__doc__.split("\n\n")[0])
    # in this order, an ambiguous prefix (--d, --l, --o) lists its matches as it always did
    for options in (PaperRun, PaperConfig, StepChoice):
        add_options(p, options)
    return p


def main(argv=None) -> int:
    """Entry point of ``python -m pipelines paper``: 0 on success, 2 on bad input (one line, also when a
    step fails on bad input); a step that fails on a bug keeps its traceback."""
    return run_command(_main, argv)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(logging.INFO)
    cfg = from_args(PaperConfig, args)
    for name, path in (("--shapenet", cfg.shapenet), ("--pix3d", cfg.pix3d)):
        if path is not None:
            check_folder(path, name)
    resolve_device(args.device)  # checked here, before any step runs
    steps = make_steps(cfg)
    check_steps(steps, args.only, args.start)
    if args.list:
        for s in steps:
            print(f"{s.name:22s} {s.help}")
        return 0
    if args.dry_run:
        out = check_writable(Path(cfg.out))
        plan = make_plan(cfg)
        print(format_plan(plan))
        out.mkdir(parents=True, exist_ok=True)
        atomic_json(out / "plan.json", dict(plan), indent=1, sort_keys=False, allow_nan=False)
        print(f"plan written to {out / 'plan.json'}")
        return 0
    resume = "python -m pipelines paper " + " ".join(shlex.quote(a) for a in argv if a != "--fresh")
    run_steps(steps, Path(cfg.out), resume, only=args.only, start=args.start, fresh=args.fresh, owned=PAPER_LAYOUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
