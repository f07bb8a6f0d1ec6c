"""The evaluation's per-model records and the task its workers run.

Every model's record (:meth:`recon.evaluation.tally.Scorer.score`) is written, as soon as it is
scored, to ``<report>/records/<index>.json`` (atomically: complete or absent), beside
``settings.json``, the settings the records were made with (:func:`settings_key`: the data, the
runs' checkpoints, split, view, fusion, ICP and the other figures' settings). A rerun into the
same report folder scores only the models without a record; records of other settings are
refused in one line (:class:`RecordStore`).

The work goes out as batches of ``batch_size`` consecutive models (:class:`BatchTask`), always
aligned on multiples of ``batch_size`` over the split, so that the nets see the same batches
however the models are spread over processes and reruns; :func:`run_batch` is what a worker
(this process, a loky process or a Dask worker) runs for one of them.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import InputError
from common.files import atomic_json
from common.plain import to_plain
from common.workers import trim_heap

#: the records' folder in a report folder
FOLDER = "records"
#: the settings file in it
SETTINGS = "settings.json"


def settings_key(data: Path, runs: dict, settings: dict) -> dict:
    """What the records of an evaluation depend on: the data folder's manifest (its digest), each
    run's checkpoint (kind -> digest) and ``settings`` (split, view, fusion, ICP, ...)."""
    from datagen.shards import MANIFEST, sha256_file
    from recon.train.runs import check_run

    return {"data_manifest": sha256_file(Path(data) / MANIFEST),
            "runs": {kind: sha256_file(check_run(run)) for kind, run in sorted(runs.items())},
            **to_plain(settings, unknown="str")}


def _differences(a: dict, b: dict) -> list[str]:
    return [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


class RecordStore:
    """The records folder of a report: ``claim(key)`` once, then ``has`` / ``write`` / ``read``."""

    def __init__(self, folder):
        self.folder = Path(folder)

    def claim(self, key: dict) -> None:
        """Take the folder for records made with ``key`` (:func:`settings_key`). Raises InputError
        naming the folder and the settings that differ when its records were made with others."""
        path = self.folder / SETTINGS
        self.folder.mkdir(parents=True, exist_ok=True)
        key = json.loads(json.dumps(key))
        if path.is_file():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                raise InputError(path, f"unreadable ({type(e).__name__}); remove the folder to start over") from None
            diff = _differences(old, key)
            if diff:
                raise InputError(self.folder, f"holds records of other settings ({', '.join(diff)} differ); "
                                              "evaluate into another --out, or remove the folder to start over")
        else:
            atomic_json(path, key)

    def path(self, index: int) -> Path:
        return self.folder / f"{index:07d}.json"

    def done(self) -> set[int]:
        """The model indices that have a record."""
        return {int(p.stem) for p in self.folder.glob("[0-9]*.json") if p.stem.isdigit()}

    def has(self, index: int) -> bool:
        return self.path(index).is_file()

    def write(self, index: int, record: dict) -> None:
        atomic_json(self.path(index), to_plain(record, unknown="str"), indent=None, sort_keys=False)

    def read(self, index: int) -> dict:
        return json.loads(self.path(index).read_text())


def aligned_batches(todo, batch_size: int, n_rows: int) -> list[tuple[int, int, list[int]]]:
    """``(start, stop, indices to score)`` of the batches of ``batch_size`` consecutive models
    (aligned on its multiples, the last one cut at ``n_rows``) that hold the indices ``todo``."""
    out: dict[int, list[int]] = {}
    for i in sorted(todo):
        out.setdefault(i // batch_size * batch_size, []).append(i)
    return [(s, min(s + batch_size, n_rows), idx) for s, idx in sorted(out.items())]


@dataclass
class BatchTask:
    """One batch of an evaluation, for :func:`run_batch` (picklable)."""

    data: str
    runs: list[str]
    options: object        # recon.evaluation.scoring.EvaluateOptions
    scorer: object         # recon.evaluation.tally.Scorer
    start: int             # the batch: models start..stop-1 of the split go through the nets
    stop: int
    todo: list[int]        # the models of the batch to score (those without a record)
    records: str           # the records folder
    nn_threads: int | None = None  # nearest-neighbour threads of the worker (None: every core)


#: the worker's models and nets, kept between its tasks: key -> (ModelRows, Reconstructor)
_LOADED: dict = {}


def loaded_key(data, runs, options) -> tuple:
    return (str(data), tuple(runs), str(options.device), repr(options.fusion), options.U, options.scale_fusion,
            options.split)


def remember(key: tuple, rows, rec) -> None:
    """Keep ``(rows, rec)`` for the tasks of ``key`` in this process (the parent's, for one job)."""
    _LOADED.clear()
    _LOADED[key] = (rows, rec)


def reconstructor(rows, runs, options, device):
    """The Reconstructor of ``runs`` (none: the oracle's only) for the models ``rows`` under the
    evaluation's ``options``, its nets on ``device``: the parent's and every worker's."""
    from recon.inference.reconstructor import Reconstructor

    kw = dict(device=device, fusion=options.fusion, U=options.U, K=rows.K, extrinsics=rows.view_extrinsic,
              scale_fusion=options.scale_fusion)
    return Reconstructor.from_runs(runs, **kw) if runs else Reconstructor(**kw)


def _load(task: BatchTask):
    key = loaded_key(task.data, task.runs, task.options)
    if key not in _LOADED:
        from recon.data.datasets import ModelRows

        o = task.options
        rows = ModelRows(task.data, None if o.split == "all" else o.split)
        remember(key, rows, reconstructor(rows, task.runs, o, o.device))
    return _LOADED[key]


@contextlib.contextmanager
def _threads(nn_threads: int | None):
    """torch on one thread while the block runs (a convolution's last bits depend on its threads:
    one thread in every process keeps the figures the same for any number of processes), the
    nearest-neighbour queries on ``nn_threads`` (None: as they are; their figures do not depend on it)."""
    import torch

    from recon.ops import metrics

    torch_threads = torch.get_num_threads()
    nn_before = metrics.set_threads(nn_threads) if nn_threads else None
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(torch_threads)
        if nn_threads:
            metrics.set_threads(nn_before)


def run_batch(task: BatchTask) -> dict:
    """Reconstruct the models ``task.start .. task.stop - 1`` and score and record those of
    ``task.todo`` still without a record; return ``{"scored", "nets_seconds", "metrics_seconds", "worker"}``
    (its process id) and the wall-clock ``began`` / ``ended`` of the task."""
    began = time.time()
    store = RecordStore(task.records)
    todo = [i for i in task.todo if not store.has(i)]
    if not todo:
        out = {"scored": 0, "nets_seconds": 0.0, "metrics_seconds": 0.0, "worker": os.getpid()}
    else:
        with _threads(task.nn_threads):
            out = _score_batch(task, store, todo)
    return {**out, "began": began, "ended": time.time()}


def _score_batch(task: BatchTask, store: RecordStore, todo: list[int]) -> dict:
    rows, rec = _load(task)
    o, scorer = task.options, task.scorer
    items = [rows.read(i, scorer.columns(o.oracle)) for i in range(task.start, task.stop)]
    view = scorer.view
    clouds = [dict() for _ in items]
    t0 = time.perf_counter()
    if rec.nets:
        rgb = np.stack([it["rgb"][view] for it in items])
        mask = np.stack([it["mask"][view] for it in items]).astype(bool)
        for c, r in zip(clouds, rec.reconstruct_batch(rgb, mask)):
            c.update({m: r[m] for m in rec.methods}, _coord=r["coord"])
    nets = (time.perf_counter() - t0) / len(items)
    t_metrics = 0.0
    for i in todo:
        it, c = items[i - task.start], clouds[i - task.start]
        t1 = time.perf_counter()
        if o.oracle:
            c["oracle"] = rec.oracle(it["view_depth"], it["view_texture"])
            c["P_d_gt"] = it["coord"][view].astype(np.float32)[it["coord_mask"][view].astype(bool)]
        record = scorer.score(it, c)
        seconds = time.perf_counter() - t1
        t_metrics += seconds
        store.write(i, {**record, "index": i, "seconds": {"nets": nets, "metrics": seconds}})
        trim_heap()
    return {"scored": len(todo), "nets_seconds": nets * len(todo), "metrics_seconds": t_metrics,
            "worker": os.getpid()}
