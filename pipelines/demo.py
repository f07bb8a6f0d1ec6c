"""The demo: the whole method on the built-in procedural shapes, as one task folder (its command:
:mod:`pipelines.commands.demo`).

Steps (each skipped when already done; ``--fresh`` starts over):

1. ``build``: the ``demo`` dataset of the catalogue (procedural, seen and unseen categories).
2. ``coord-good`` / ``coord-bad``: the 2D-3D nets, on all input views per object and on one.
3. ``stage2``: partial views of the train split from the bad net, of the test split from the good net.
4. ``mdcn`` / ``mtdcn``: the completion nets on the stage-2 folder.
5. ``evaluate``: the paper's tables on the test split (S_dt, S_d+t, S_d, P_d); ``oracle``: the
   ground-truth views fused, the ceiling of the method.
6. ``predict``: a few test images through the whole method (PLY + picture + arrays:
   :mod:`pipelines.examples`).
7. ``report``: ``OUT/report.md`` with its pictures.

``--size tiny`` runs the same chain on a few models for a few steps (the smoke test).
The chain is the one of every task folder (:func:`pipelines.task.task_steps`), with the
demo's step names and help lines (:data:`NAMES`, :data:`HELP`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .steps import Step
from .task import Dataset, Task, task_steps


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
    icp_iterations: int = 20
    """ICP iteration cap of the evaluation (the authors' 1000 costs minutes per method on a CPU; on
    demo-val, 20 gave the ICP figures of 50 within 1% in half the evaluation time)."""
    coord_batch: int = 16
    completion_batch: int = 4
    net_size: dict | None = None
    """``build_net`` size of every net (None: the cpu-small preset fitted to the data)."""
    mask_head: bool = False
    """completion nets with a mask channel (``TrainConfig.mask_head``)."""
    mdcn_ema: float = 0.0
    """MDCN's weights averaged with this decay per step (``TrainConfig.ema``; 0: the last step's)."""


SIZES = {
    # MTDCN gives S_d+t its colours only (its geometry is MDCN's): one epoch, MDCN the larger share;
    # MDCN's moving average of the weights (0.999: about one epoch) was chosen on demo-val (README)
    "demo": DemoSize(dataset="demo", coord_epochs=18, completion_epochs=7, mtdcn_epochs=1, mask_head=True,
                     mdcn_ema=0.999),
    "tiny": DemoSize(dataset="smoke", coord_epochs=20, completion_epochs=60, max_steps=None, predict_examples=2,
                     eval_limit=4, coord_batch=4, completion_batch=2, mask_head=True,
                     net_size={"n_down": 5, "base": 8, "max_channels": 32, "dropout_inner": 1}),
}


#: The demo's step names where they are not the step's role (:attr:`pipelines.task.Task.names`) and help lines.
NAMES = {"train-coord-good": "coord-good", "train-coord-bad": "coord-bad", "train-mdcn": "mdcn",
         "train-mtdcn": "mtdcn", "examples": "predict"}
HELP = {
    "train-coord-good": "train the good 2D-3D net (all input views per object)",
    "train-coord-bad": "train the bad 2D-3D net (one input view per object)",
    "stage2": "partial views: train split from the bad net, test split from the good net",
    "train-mdcn": "train MDCN (depth completion of the 8 views)",
    "train-mtdcn": "train MTDCN (texture + depth completion)",
    "evaluate": "per-category tables on the test split",
    "oracle": "fuse the ground-truth views (the method's ceiling) and the filter ablation",
    "examples": "a few test images through the whole method",
    "report": "write report.md",
}


def demo_task(out: Path, size: DemoSize, jobs: int, backend: str, threads: int = 0) -> Task:
    """The demo as one task folder ``out``."""

    def train_config(kind: str, views: str, role: str):
        from recon.train.config import TrainConfig

        epochs = {"coord": size.coord_epochs, "mdcn": size.completion_epochs,
                  "mtdcn": size.mtdcn_epochs or size.completion_epochs}[kind]
        return TrainConfig(preset="cpu-small", net_size=size.net_size, epochs=epochs,
                           decay_epochs=max(epochs // 2, 0),
                           batch_size=size.coord_batch if kind == "coord" else size.completion_batch, views=views,
                           seed=1 if role == "bad" else 0, device="auto", max_steps=size.max_steps,
                           threads=threads, mask_head=size.mask_head and kind != "coord",
                           ema=size.mdcn_ema if kind == "mdcn" else 0.0)

    evaluate = {"limit": size.eval_limit, "icp_iterations": size.icp_iterations}
    return Task(root=out, folder="", label="", datasets=[Dataset("data", size.dataset)], train_config=train_config,
                jobs=jobs, backend=backend, limit=size.limit, evaluate_options=evaluate,
                oracle_options={**evaluate, "filter_ablation": True}, n_examples=size.predict_examples, names=NAMES,
                help={"build": f"build the {size.dataset!r} dataset (procedural, seen + unseen categories)", **HELP})


def make_steps(out: Path, size: DemoSize, jobs: int, backend: str, threads: int = 0) -> list[Step]:
    return task_steps(demo_task(out, size, jobs, backend, threads))
