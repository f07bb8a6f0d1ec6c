"""The paper's protocol as steps, with the ``paper`` preset (its command: :mod:`pipelines.commands.paper`).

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

``OUT/paper.md`` puts our figures beside the paper's published ones
(:func:`pipelines.comparison.comparison_markdown`, the tables of ``paper_numbers.yaml``,
transcribed from the paper). Each task folder is made by the chain the demo runs too
(:func:`pipelines.task.task_steps`; the list of every step: :func:`make_steps`). The plan
of a dry run: :mod:`pipelines.plan`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.files import atomic_write
from common.options import option
from common.workers import backend_option, jobs_option, scheduler_option
from datagen.settings import limit_option
from recon.device import device_option

from .comparison import comparison_markdown
from .steps import Step
from .task import Dataset, Task, task_steps

#: render settings of the ``--tiny`` smoke run and its dry run (tests; not the datasets' settings)
TINY_RENDER = {"resolution": 32, "views": 2, "spp": 4, "points": 2000}
#: net size of the ``--tiny`` smoke run
TINY_NET = {"n_down": 3, "base": 4, "max_channels": 16, "dropout_inner": 1}


@dataclass
class PaperConfig:
    """Settings of one ``python -m pipelines paper`` run (each field but ``preset`` is an option)."""

    shapenet: str = option(help="ShapeNetCore root (v1 or v2 layout)")
    out: str = option(help="output folder (A/, B/, C/, paper.md, state.json)")
    pix3d: str | None = option(None, default_text="no task C", help="Pix3D root (holding pix3d.json): adds task C")
    jobs: int = jobs_option(help="worker processes of the builds and evaluations")
    backend: str = backend_option(help="how the build and evaluation workers run: joblib's loky or Dask")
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


TASK_TITLES = {"A": "multi-category (ShapeNet 13 seen + 6 unseen)", "B": "single category (ShapeNet chairs)",
               "C": "Pix3D (task A's nets)"}

#: Example predictions per task.
EXAMPLES = 4


def epochs_of(cfg: PaperConfig) -> int | None:
    """The epochs of every training: ``--epochs``, 1 with ``--tiny``, else None (the preset's)."""
    return cfg.epochs if cfg.epochs is not None else (1 if cfg.tiny else None)


def _train_config(cfg: PaperConfig, views: str, kind: str = "coord"):
    from recon.train.config import TrainConfig

    epochs = epochs_of(cfg)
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

