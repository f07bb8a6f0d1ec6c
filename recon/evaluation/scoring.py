"""The method on the test models, in the paper's tables (:func:`evaluate`; the command line:
``python -m recon evaluate``, :mod:`recon.commands.evaluate`).

For every model of the chosen split (``test`` by default) the input view
``--view`` (0 by default: the paper evaluates one view per test object) is
reconstructed (:class:`recon.inference.reconstructor.Reconstructor`) and each cloud is compared
with the model's ground-truth ``points`` by :func:`recon.ops.metrics.evaluate_cloud`
(Chamfer distance x 100, Euclidean; F-scores; the same after ICP).

Methods (columns): ``S_dt``, ``S_d+t``, ``P_d`` (the partial shape from the
predicted coordinates, the paper's ablation) and ``S_d``, as far as the given
runs allow. ``--oracle`` adds ``oracle`` (fusion of the ground-truth views: the
method's ceiling) and ``P_d_gt`` (the partial shape from the ground-truth
coordinates); it needs no runs. ``--filter-ablation`` fuses the ground-truth
views with each filter combination (none / vote / vote+box / vote+box+radius /
depth-consistent vote+box+radius) and tabulates what each does.

Written to the ``--out`` folder:

* ``metrics.md``: per-category tables for the seen and the unseen categories
  (rows: categories and their mean, columns: methods, cells ``CD (CD after ICP)``),
  F-score tables at each threshold, the filter ablation;
* ``metrics.csv``: one row per model and method with every metric (the filter
  ablation's clouds as methods ``oracle/<filters>``);
* ``metrics.json``: per-category and mean figures per method, seen and unseen
  separately, plus the settings, the run folders and the data folder.

On a Pix3D build (rows with a ``points_1024`` dataset: the photographs are the
input views, datagen.sources.pix3d_photos) every cloud is also compared with the model's 1,024
ground-truth points (the paper's Table 3 protocol) besides the stored ``points``
(40,000 there: the supplementary's); ``metrics.md`` then opens with Table 3's
layout (seen categories, their mean, unseen categories, their mean; CD before and
after ICP, both point counts), and the 2D-3D net's coordinate error on the photos
(mean distance of the predicted to the aligned ground-truth object coordinates
over the pixels where both the photo's mask and the aligned ``coord_mask`` hold)
is tabulated per category (``coord_error`` in the CSV). ICP there is the authors': each
cloud aligned once onto 6,000 points of the dense ``points`` and that aligned cloud scored
against both sets (``icp_reference="dense"``; ``"scored"``: aligned onto each set scored). Every report times the
evaluation per model (``timing``).

The mean rows are the paper's (:mod:`recon.evaluation.means`): over models for seen categories
(weighted by the 3D-R2N2 test split's counts on ShapeNet's test split of the paper's
categories, else by the models evaluated), over categories for unseen ShapeNet categories, over
images on Pix3D; each table also gives the other mean (``means`` in the JSON, ``mean_kind``
naming the paper's). An empty predicted cloud has no Chamfer distance: it is left
out of the CD means, counted in ``n_empty``, and scores 0 in the F-score means.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path


from common import workers
from common.files import check_folder, check_writable, folder_lock
from common.options import option
from common.progress import Progress, check_every, progress_option
from recon.device import device_option, resolve_device
from recon.evaluation import records
from recon.evaluation.means import mean_kind, r2n2_weights
from recon.evaluation.report import metric_names, write_report
from recon.evaluation.tally import Scorer, Tally
from recon.inference.reconstructor import InputError, Reconstructor
from recon.ops import metrics
from recon.ops.fusion import FusionConfig
from recon.ops.geometry import u_option

log = logging.getLogger(__name__)


#: Column order of the tables.
TABLE_ORDER = ("S_dt", "S_d+t", "P_d", "S_d", "oracle", "P_d_gt")


#: Filter combinations of the ablation: name -> FusionConfig fields changed.
ABLATION = (
    ("none", {"vote": False, "box": False, "radius": False}),
    ("vote", {"vote": True, "box": False, "radius": False}),
    ("vote+box", {"vote": True, "box": True, "radius": False}),
    ("vote+box+radius", {"vote": True, "box": True, "radius": True}),
    ("depth-consistent vote+box+radius", {"vote": True, "vote_depth_consistent": True, "box": True,
                                          "radius": True}),
)


#: what ICP aligns a prediction onto where a model has two ground-truth sets
ICP_REFERENCES = ("dense", "scored")


@dataclass(kw_only=True)
class EvaluateOptions:
    """The settings of :func:`evaluate`, each also an option of ``python -m recon evaluate`` (but
    ``fusion`` and ``thresholds``); the command's folders are :class:`recon.commands.evaluate.EvaluateCommand`."""

    oracle: bool = option(False, help="also fuse the ground-truth views (no runs needed)")
    filter_ablation: bool = option(False, help="table of what each fusion filter does on the ground-truth views")
    split: str = option("test", help="split to evaluate, or 'all'")
    limit: int | None = option(None, range=(1, None), unit="models", default_text="all",
                               help="evaluate only the first N models")
    icp: bool = option(True, flag="--no-icp", negate=True,
                       help="also report the ICP-aligned figures")
    icp_iterations: int = option(1000, range=(1, 100_000), unit="iterations",
                                 help="ICP iteration cap (1000: the authors' evaluation)")
    icp_sample: int = option(6000, range=(1, 10**7), unit="points", help="points per cloud used by ICP")
    icp_reference: str = option("dense", choices=ICP_REFERENCES,
                                help="what ICP aligns onto where a model has two ground-truth sets (Pix3D): "
                                     "'dense', once onto the dense set (40,000 points), that cloud scored "
                                     "against both (the authors' evaluation); 'scored', onto each set scored")
    nn: str = option("auto", help="where the nearest neighbours of the metrics and ICP are found: 'kdtree' "
                                  "(scipy's cKDTree on the CPU cores), a torch device (cpu, cuda, cuda:N; exact, "
                                  "brute force), or 'auto': the nets' device when it is CUDA, else 'kdtree'")
    view: int = option(0, range=(0, 1023), help="input view of each model")
    device: str = device_option("cpu")
    batch_size: int = option(8, range=(1, 4096), unit="models", help="models per network call")
    jobs: int = workers.jobs_option(help="worker processes the models are spread over (one thread each when more than one)")
    backend: str = workers.backend_option()
    scheduler: str | None = workers.scheduler_option(help="address of a dask.distributed scheduler whose workers "
                                                          "evaluate (tcp://host:8786; with --backend dask)")
    U: int = u_option()
    scale_fusion: bool = option(True, flag="--no-fusion-scaling", negate=True,
                                help="rescale the fusion filters' sizes from 256 x 256 to the data resolution "
                                     "(off: the paper's sizes at any resolution)")
    progress: bool = option(True, flag="--quiet", negate=True,
                            help="show the progress and log at INFO (off: warnings only)")
    progress_every: float = progress_option()
    fusion: FusionConfig | None = option(None, cli=False,
                                         help="fusion filters at 256 x 256 (None: the paper's, FusionConfig())")
    thresholds: tuple[float, ...] = option(metrics.FSCORE_THRESHOLDS, cli=False, help="F-score thresholds")


def evaluate(data, runs=(), out=None, options: EvaluateOptions | None = None) -> dict:
    """Evaluate runs (and/or the oracle) on the models of ``options.split`` of build folder ``data``.

    Args:
        data: model build folder (manifest.yaml + shards).
        runs: run folders (kinds read from their checkpoints; coord is required
            unless ``options.oracle``); any of coord, mdcn, mtdcn.
        out: report folder for metrics.md / .csv / .json and the per-model records (created; a
            rerun into it scores only the models without a record,
            :mod:`recon.evaluation.records`); None: write nothing.
        options: :class:`EvaluateOptions` (default ``EvaluateOptions()``): ``oracle`` also fuses
            the ground-truth views (method ``oracle``) and takes ``P_d_gt`` from the ground-truth
            coordinates; ``split``, ``limit`` (the first models only), ``view`` (the input view),
            ``icp`` (also the figures after ICP alignment), ``device`` and ``batch_size`` (models
            per network call) of the nets; ``fusion``: filters at 256 x 256, which
            ``scale_fusion`` rescales to the data resolution
            (:func:`recon.inference.reconstructor.fusion_for_resolution`); ``filter_ablation``
            also fuses the ground-truth views with each filter combination of :data:`ABLATION`;
            ``U``: sub-pixel buffer of the joint projection; ``jobs``, ``backend``,
            ``scheduler``: where the batches of models run (:func:`common.workers.run_tasks`);
            ``progress``: a tqdm bar on a terminal, else a log line every ``progress_every``
            seconds (:class:`common.progress.Progress`).

    Returns:
        The report (the content of metrics.json): ``data``, ``runs``, ``settings``,
        ``fusion``, ``fusion_effective``, ``methods``, ``n_models``, ``models`` (keys),
        ``groups`` (:func:`recon.evaluation.report.aggregate`), ``filter_ablation`` (name ->
        group -> mean figures) when asked; plus ``records`` (per model and method), which is
        not written to the JSON (it is metrics.csv).
    """
    o = EvaluateOptions() if options is None else options
    data, runs = _check_options(data, runs, out, o)
    o = dataclasses.replace(o, fusion=FusionConfig() if o.fusion is None else o.fusion)
    progress_every = check_every(o.progress_every)
    rows, n = _model_rows(data, o.split, o.limit, o.view)
    # on an external cluster the nets run on the workers' devices (--device names theirs): here
    # they are only loaded, on the CPU, to check the runs
    remote = o.backend == "dask" and bool(o.scheduler)
    rec = records.reconstructor(rows, runs, o, "cpu" if remote else o.device)
    if runs and "coord" not in rec.nets:
        raise InputError("--runs", "the runs must include a coord (2D-3D) run")
    o = dataclasses.replace(o, device=str(o.device) if remote else str(rec.device))
    scorer = _scorer(rows, rec, o, remote)
    manifest = rows.index.manifest
    tally = Tally(scorer, _mean_settings(manifest, o.split))
    settings = _settings(o, scorer)
    with contextlib.ExitStack() as stack:
        if out is None:
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="evaluate-")))
        else:
            folder = Path(out) / records.FOLDER
            stack.enter_context(folder_lock(out, "evaluation"))
        store = records.RecordStore(folder)
        depends = {k: v for k, v in settings.items() if k not in ("limit", "device")}
        store.claim(records.settings_key(data, rec.runs, {**depends, "fusion": dataclasses.asdict(o.fusion)}))
        if not remote:
            records.remember(records.loaded_key(data, runs, o), rows, rec)
        timing = _run(data, runs, o, scorer, store, n, len(rows), (o.progress, progress_every))
        recs = [store.read(i) for i in range(n)]
    for r in recs:
        tally.add(r)
    width = rows.index.column_shape("rgb")[2] if n else None
    report = {
        "data": str(data.resolve()),
        "runs": {k: str(Path(v).resolve()) for k, v in rec.runs.items()},
        "settings": settings,
        "fusion": dataclasses.asdict(o.fusion),
        "fusion_effective": dataclasses.asdict(rec.fusion_config(width) if width else o.fusion),
        "methods": tally.methods,
        "n_models": n,
        "models": tally.keys,
    }
    names = metric_names(scorer.metric_options["thresholds"])
    figures = tally.figures(names)
    report.update(groups=figures.pop("groups"), gt_points=figures.pop("gt_points"),
                  timing={**timing, **_model_seconds(recs)}, **figures)
    if out is not None:
        write_report(report, tally.csv_records(), out, names)
    report["records"] = tally.records
    return report


def _scorer(rows, rec: Reconstructor, o: EvaluateOptions, remote: bool = False) -> Scorer:
    """How the models of ``rows`` are scored under the options ``o`` (``remote``: on an external
    cluster's workers, where ``--nn`` names their device)."""
    methods = list(rec.methods) + (["oracle", "P_d_gt"] if o.oracle else [])
    gt_points = _gt_points(rows.index)
    ablation = [(name, dataclasses.replace(o.fusion, **chg)) for name, chg in ABLATION] if o.filter_ablation else []
    thresholds = tuple(float(t) for t in o.thresholds)
    return Scorer(methods=[m for m in TABLE_ORDER if m in methods], gt_points=gt_points, view=o.view,
                  cats=rows.index.manifest.get("categories") or {},
                  metric_options=dict(icp=o.icp, thresholds=thresholds, icp_sample=o.icp_sample,
                                      icp_iterations=o.icp_iterations,
                                      nn=_nn(o.nn, o.device if remote else rec.device, check=not remote)),
                  coord_error=bool(rec.nets) and rows.index.column_shape("coord") is not None
                  and "points_1024" in gt_points,
                  ablation=ablation, ablation_views=(rows.K, rows.view_extrinsic, o.scale_fusion),
                  icp_reference="points" if o.icp_reference == "dense" and len(gt_points) > 1 else None)


def _nn(nn: str, device, check: bool = True) -> str | None:
    """The ``nn`` of :func:`recon.ops.metrics.evaluate_cloud` for option ``--nn`` and the nets'
    ``device`` (``check``: the device must be here)."""
    if nn == "auto":
        return str(device) if str(device).split(":")[0] == "cuda" else None
    if nn == "kdtree":
        return None
    return str(resolve_device(nn, "--nn")) if check else nn


def _settings(o: EvaluateOptions, scorer: Scorer) -> dict:
    """The report's ``settings`` (all but ``limit`` and ``device`` are also what the records depend on)."""
    return {"split": o.split, "view": o.view, "limit": o.limit, "icp": o.icp, "oracle": o.oracle,
            "icp_iterations": o.icp_iterations, "icp_sample": o.icp_sample,
            "icp_reference": o.icp_reference if len(scorer.gt_points) > 1 else "scored",
            "U": o.U, "device": o.device, "scale_fusion": o.scale_fusion,
            "thresholds": list(scorer.metric_options["thresholds"]), "batch_size": o.batch_size,
            "nn": scorer.metric_options["nn"] or "kdtree",
            "filter_ablation": o.filter_ablation, "bn_mode": "eval (running statistics)"}


def _run(data, runs, o: EvaluateOptions, scorer: Scorer, store, n: int, n_rows: int, progress) -> dict:
    """Score the first ``n`` models still without a record in ``store`` on the workers ``o``
    says; return this run's wall time and models."""
    done = store.done()
    todo = [i for i in range(n) if i not in done]
    nn_threads = None if o.backend == "loky" and o.jobs <= 1 else 1
    tasks = [records.BatchTask(data=str(data), runs=runs, options=o, scorer=scorer, start=s, stop=e, todo=idx,
                               records=str(store.folder), nn_threads=nn_threads)
             for s, e, idx in records.aligned_batches(todo, o.batch_size, n_rows)]
    if n - len(todo):
        log.info("evaluate: %d of %d models already have a record in %s", n - len(todo), n, store.folder)
    bar = Progress("evaluate", n, "model", enabled=o.progress and progress[0], every=progress[1], done=n - len(todo))
    t0 = time.perf_counter()

    start = time.time()
    spans: dict = {}  # worker -> [start of its first task, end of its last] (wall clock)

    def consume(results):
        for r in results:
            span = spans.setdefault(r["worker"], [r["began"], r["ended"]])
            span[0], span[1] = min(span[0], r["began"]), max(span[1], r["ended"])
            bar.update(r["scored"])

    try:
        workers.run_tasks(records.run_batch, tasks, consume, backend=o.backend, jobs=o.jobs, scheduler=o.scheduler,
                          package="recon", error=lambda msg: InputError("--scheduler", msg))
    finally:
        bar.close()
    end = time.time()
    return {"seconds": time.perf_counter() - t0, "models": len(todo), "jobs": o.jobs, "worker_processes": len(spans),
            "backend": o.backend, **_idle(spans, start, end)}


def _idle(spans: dict, start: float, end: float) -> dict:
    """Where the workers' time went besides their tasks: the mean seconds from the start until a
    worker began its first task (its start-up: the process and its imports; the data and the nets
    load in that task) and from its last task's end until the end (the last batches' tail and the
    pool's shutdown)."""
    if not spans:
        return {"worker_start_seconds": 0.0, "worker_tail_seconds": 0.0}
    return {"worker_start_seconds": sum(b - start for b, _ in spans.values()) / len(spans),
            "worker_tail_seconds": sum(end - e for _, e in spans.values()) / len(spans)}


def _model_seconds(recs: list[dict]) -> dict:
    """Per-model times of the records (summed over every run that made them)."""
    nets = sum(r["seconds"]["nets"] for r in recs)
    met = sum(r["seconds"]["metrics"] for r in recs)
    k = max(len(recs), 1)
    return {"seconds_per_model": (nets + met) / k, "reconstruct_seconds_per_model": nets / k,
            "metrics_seconds_per_model": met / k}


def _check_options(data, runs, out, options: EvaluateOptions):
    """``(data folder, run folders as str)`` once the folders and the integer options are checked."""
    data = check_folder(data, what="data folder")
    if not (data / "manifest.yaml").is_file():
        raise InputError(data, "has no manifest.yaml (not a built dataset)")
    if out is not None:
        check_writable(out)
    for name in ("limit", "batch_size", "U", "icp_iterations", "icp_sample", "view", "jobs"):
        v, lo = getattr(options, name), 0 if name == "view" else 1
        if v is not None and (int(v) != v or v < lo):
            raise InputError("--" + name.replace("_", "-"), f"must be an integer >= {lo}, got {v}")
    if options.backend not in workers.BACKENDS:
        raise InputError("--backend", f"unknown backend {options.backend!r} ({', '.join(workers.BACKENDS)})")
    if options.scheduler and options.backend != "dask":
        raise InputError("--scheduler", "needs --backend dask")
    runs = [str(r) for r in (runs or [])]
    if not runs and not options.oracle and not options.filter_ablation:
        raise InputError("--runs", "give --runs (at least a coord run) or --oracle")
    return data, runs


def _model_rows(data, split: str, limit, view: int):
    """``(the split's ModelRows, the number of models to evaluate)``."""
    from recon.data.datasets import ModelRows

    rows = ModelRows(data, None if split == "all" else split)
    if len(rows) == 0:
        raise InputError("--split", f"{data} has no models in split {split!r}")
    if not 0 <= view < rows.n_views:
        raise InputError("--view", f"{view} is out of range: the models of {data} have {rows.n_views} input views")
    return rows, len(rows) if limit is None else max(0, min(int(limit), len(rows)))


def _mean_settings(manifest: dict, split: str) -> tuple[dict, dict]:
    """``(group -> kind of its mean row, group -> category weights or None)`` of a build: the
    paper's means (:func:`recon.evaluation.means.mean_kind`), ShapeNet's seen categories weighted
    by the 3D-R2N2 test counts on ShapeNet's test split of the paper's categories."""
    stype = (manifest.get("source") or {}).get("type")
    cats = manifest.get("categories") or {}
    seen = list(cats) if isinstance(cats, (list, tuple)) else list(cats.get("seen") or [])
    kinds = {g: mean_kind(g, stype) for g in ("seen", "unseen", "other")}
    return kinds, {"seen": r2n2_weights(seen, stype, split)}


def _gt_points(index) -> dict:
    """Ground-truth point sets a cloud is compared with -> their point counts: ``points``, and
    on a Pix3D build ``points_1024`` first (both protocols)."""
    shape = index.column_shape("points")
    counts = {"points": int(shape[0]) if shape else None}
    shape = index.column_shape("points_1024")
    return counts if shape is None else {"points_1024": int(shape[0]), **counts}
