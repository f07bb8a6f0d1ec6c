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

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.files import check_folder, check_writable
from common.options import option
from common.progress import Progress, check_every, progress_option
from recon.device import device_option
from recon.evaluation.means import mean_kind, r2n2_weights
from recon.evaluation.report import GROUPS, aggregate, coord_summary, group_of, metric_names, write_report
from recon.inference.reconstructor import InputError, Reconstructor, fusion_for_resolution, oracle as fuse_oracle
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
    view: int = option(0, range=(0, 1023), help="input view of each model")
    device: str = device_option("cpu")
    batch_size: int = option(8, range=(1, 4096), unit="models", help="models per network call")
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
        out: report folder for metrics.md / .csv / .json (created); None: write nothing.
        options: :class:`EvaluateOptions` (default ``EvaluateOptions()``): ``oracle`` also fuses
            the ground-truth views (method ``oracle``) and takes ``P_d_gt`` from the ground-truth
            coordinates; ``split``, ``limit`` (the first models only), ``view`` (the input view),
            ``icp`` (also the figures after ICP alignment), ``device`` and ``batch_size`` (models
            per network call) of the nets; ``fusion``: filters at 256 x 256, which
            ``scale_fusion`` rescales to the data resolution
            (:func:`recon.inference.reconstructor.fusion_for_resolution`); ``filter_ablation``
            also fuses the ground-truth views with each filter combination of :data:`ABLATION`;
            ``U``: sub-pixel buffer of the joint projection; ``progress``: a tqdm bar on a
            terminal, else a log line every ``progress_every`` seconds
            (:class:`common.progress.Progress`).

    Returns:
        The report (the content of metrics.json): ``data``, ``runs``, ``settings``,
        ``fusion``, ``fusion_effective``, ``methods``, ``n_models``, ``models`` (keys),
        ``groups`` (:func:`recon.evaluation.report.aggregate`), ``filter_ablation`` (name ->
        group -> mean figures) when asked; plus ``records`` (per model and method), which is
        not written to the JSON (it is metrics.csv).
    """
    o = EvaluateOptions() if options is None else options
    data, runs = _check_options(data, runs, out, o)
    fusion = FusionConfig() if o.fusion is None else o.fusion
    progress_every = check_every(o.progress_every)
    thresholds = tuple(float(t) for t in o.thresholds)
    rows, n = _model_rows(data, o.split, o.limit, o.view)
    kw = dict(device=o.device, fusion=fusion, U=o.U, K=rows.K, extrinsics=rows.view_extrinsic,
              scale_fusion=o.scale_fusion)
    rec = Reconstructor.from_runs(runs, **kw) if runs else Reconstructor(**kw)
    if runs and "coord" not in rec.nets:
        raise InputError("--runs", "the runs must include a coord (2D-3D) run")
    methods = list(rec.methods) + (["oracle", "P_d_gt"] if o.oracle else [])
    gt_points = _gt_points(rows.index)
    ablation = [(name, dataclasses.replace(fusion, **chg)) for name, chg in ABLATION] if o.filter_ablation else []
    manifest = rows.index.manifest
    tally = _Tally([m for m in TABLE_ORDER if m in methods], gt_points, o.view, manifest.get("categories") or {},
                   dict(icp=o.icp, thresholds=thresholds, icp_sample=o.icp_sample, icp_iterations=o.icp_iterations),
                   coord_error=bool(runs) and rows.index.column_shape("coord") is not None
                   and "points_1024" in gt_points,
                   ablation=ablation, ablation_views=(rows.K, rows.view_extrinsic, o.scale_fusion),
                   means=_mean_settings(manifest, o.split),
                   icp_reference="points" if o.icp_reference == "dense" and len(gt_points) > 1 else None)
    width, timing = _score_models(rows, n, tally.columns(o.oracle), o.batch_size, rec, tally, o.oracle,
                                  (o.progress, progress_every))
    report = {
        "data": str(data.resolve()),
        "runs": {k: str(Path(v).resolve()) for k, v in rec.runs.items()},
        "settings": {"split": o.split, "view": o.view, "limit": o.limit, "icp": o.icp, "oracle": o.oracle,
                     "icp_iterations": o.icp_iterations, "icp_sample": o.icp_sample,
                     "icp_reference": o.icp_reference if len(gt_points) > 1 else "scored",
                     "U": o.U, "device": str(rec.device), "scale_fusion": o.scale_fusion,
                     "thresholds": list(thresholds), "batch_size": o.batch_size,
                     "bn_mode": "eval (running statistics)"},
        "fusion": dataclasses.asdict(fusion),
        "fusion_effective": dataclasses.asdict(rec.fusion_config(width) if width else fusion),
        "methods": tally.methods,
        "n_models": n,
        "models": tally.keys,
    }
    names = metric_names(thresholds)
    figures = tally.figures(names)
    report.update(groups=figures.pop("groups"), gt_points=figures.pop("gt_points"), timing=timing, **figures)
    if out is not None:
        write_report(report, tally.csv_records(), out, names)
    report["records"] = tally.records
    return report


def _check_options(data, runs, out, options: EvaluateOptions):
    """``(data folder, run folders as str)`` once the folders and the integer options are checked."""
    data = check_folder(data, what="data folder")
    if not (data / "manifest.yaml").is_file():
        raise InputError(data, "has no manifest.yaml (not a built dataset)")
    if out is not None:
        check_writable(out)
    for name in ("limit", "batch_size", "U", "icp_iterations", "icp_sample", "view"):
        v, lo = getattr(options, name), 0 if name == "view" else 1
        if v is not None and (int(v) != v or v < lo):
            raise InputError("--" + name.replace("_", "-"), f"must be an integer >= {lo}, got {v}")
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


def _score_models(rows, n: int, cols: list[str], batch_size: int, rec: Reconstructor, tally: _Tally,
                  oracle: bool, progress: tuple[bool, float]) -> tuple[int | None, dict]:
    """Reconstruct the first ``n`` models of ``rows`` in batches and score them into ``tally``;
    return the views' width (None without models) and the report's ``timing``. ``progress``:
    (shown, seconds between two lines) of :class:`common.progress.Progress`."""
    view = tally.view
    width = None
    t_start = time.perf_counter()
    t_nets = 0.0
    bar = Progress("evaluate", n, "model", enabled=progress[0], every=progress[1])
    for start in range(0, n, max(1, int(batch_size))):
        items = [rows.read(i, cols) for i in range(start, min(n, start + batch_size))]
        width = items[0]["rgb"].shape[2]
        clouds = [dict() for _ in items]
        if rec.nets:
            t0 = time.perf_counter()
            rgb = np.stack([it["rgb"][view] for it in items])
            mask = np.stack([it["mask"][view] for it in items]).astype(bool)
            for c, r in zip(clouds, rec.reconstruct_batch(rgb, mask)):
                c.update({m: r[m] for m in rec.methods}, _coord=r["coord"])
            t_nets += time.perf_counter() - t0
        for c, it in zip(clouds, items):
            if oracle:
                c["oracle"] = rec.oracle(it["view_depth"], it["view_texture"])
                c["P_d_gt"] = it["coord"][view].astype(np.float32)[it["coord_mask"][view].astype(bool)]
            tally.add(it, c)
        bar.update(len(items))
    bar.close()
    seconds = time.perf_counter() - t_start
    return width, {"seconds": seconds, "models": n, "seconds_per_model": seconds / max(n, 1),
                   "reconstruct_seconds_per_model": t_nets / max(n, 1),
                   "metrics_seconds_per_model": (seconds - t_nets) / max(n, 1)}


class _Tally:
    """The per-model figures of an evaluation as they accumulate, and their summaries."""

    def __init__(self, methods: list[str], gt_points: dict, view: int, cats, metric_options: dict,
                 coord_error: bool, ablation: list, ablation_views: tuple, means: tuple = ({}, {}),
                 icp_reference: str | None = None):
        self.methods, self.gt_points, self.view, self.cats = methods, gt_points, view, cats
        self.metric_options = metric_options       # keyword arguments of metrics.evaluate_cloud
        self.coord_error = coord_error             # also score the predicted coordinates
        self.ablation = ablation                   # [(name, FusionConfig)] fused from the ground-truth views
        self.ablation_views = ablation_views       # (K, extrinsics, scale_fusion) of that fusion
        self.means = means                         # (kinds, weights) of aggregate
        self.icp_reference = icp_reference         # the ground-truth set ICP aligns onto (None: each scored)
        self.keys: list[str] = []
        self.records: list[dict] = []              # against ``points``, and the ablation's clouds
        self.by_gt: dict[str, list[dict]] = {g: [] for g in gt_points}
        self.coord_records: list[dict] = []
        self.ablation_records: dict[str, list[dict]] = {name: [] for name, _ in ablation}

    def columns(self, oracle: bool) -> list[str]:
        """The model columns the scoring reads (``oracle``: the oracle's clouds are scored too)."""
        cols = ["rgb", "mask"] + list(self.gt_points)
        if self.coord_error and not oracle:
            cols += ["coord", "coord_mask"]
        if oracle or self.ablation:
            cols += ["view_depth", "view_texture"]
        if oracle:
            cols += ["coord", "coord_mask"]
        return cols

    def add(self, it: dict, clouds: dict) -> None:
        """Score one model's ``clouds`` (method -> cloud) against its ground truth ``it``."""
        view = self.view
        base = {"key": it["key"], "category": it["category"], "group": group_of(it["category"], self.cats),
                "split": it["split"], "view": view}
        self.keys.append(it["key"])
        if self.coord_error and "_coord" in clouds:
            both = it["coord_mask"][view].astype(bool) & it["mask"][view].astype(bool)
            d = np.linalg.norm(clouds["_coord"].astype(np.float64) - it["coord"][view].astype(np.float64), axis=-1)
            self.coord_records.append({**base, "coord_error": float(d[both].mean()) if both.any() else None,
                                       "pixels": int(both.sum())})
            base["coord_error"] = self.coord_records[-1]["coord_error"]
        # The figures depend on the geometry only, so a cloud whose xyz was already
        # evaluated for this model reuses them: S_d is S_d+t without colour, and the
        # ablation's default filters give the oracle's cloud again.
        done, aligned = [], []

        def align(xyz):
            """``xyz`` aligned once onto the reference set (the authors' evaluation), or None."""
            if self.icp_reference is None or not self.metric_options["icp"] or not len(xyz):
                return None
            for x, a in aligned:
                if x.shape == xyz.shape and np.array_equal(x, xyz):
                    return a
            o = self.metric_options
            a = metrics.icp(xyz, it[self.icp_reference], max_iterations=o["icp_iterations"],
                            sample=o["icp_sample"])[2]
            aligned.append((xyz, a))
            return a

        def figures(cloud, gt_name="points"):
            xyz = np.asarray(cloud)[:, :3]
            for x, g, f in done:
                if g == gt_name and x.shape == xyz.shape and np.array_equal(x, xyz):
                    return f
            f = metrics.evaluate_cloud(cloud, it[gt_name], aligned=align(xyz), **self.metric_options)
            done.append((xyz, gt_name, f))
            return f

        for m in self.methods:
            for g in self.gt_points:
                r = {**base, "method": m, "gt_points": self.gt_points[g], **figures(clouds[m], g)}
                self.by_gt[g].append(r)
                if g == "points":
                    self.records.append(r)
        for name, cfg in self.ablation:
            K, E, scale = self.ablation_views
            eff = fusion_for_resolution(cfg, it["rgb"].shape[2]) if scale else cfg
            fig = figures(fuse_oracle(it["view_depth"], it["view_texture"], K, E, eff))
            self.ablation_records[name].append({**base, "method": name, **fig})
            self.records.append({**base, "method": f"oracle/{name}", **fig})

    def figures(self, names: list[str]) -> dict:
        """The report's summaries: ``groups``, ``gt_points``, and ``groups_by_gt``,
        ``coord_error``, ``filter_ablation`` where they apply."""
        kinds, weights = self.means
        out = {"groups": aggregate([r for r in self.records if r["method"] in self.methods], self.methods, names,
                                   kinds, weights),
               "gt_points": dict(self.gt_points)}
        if len(self.gt_points) > 1:
            out["groups_by_gt"] = {g: aggregate(self.by_gt[g], self.methods, names, kinds, weights)
                                   for g in self.gt_points}
        if self.coord_records:
            out["coord_error"] = coord_summary(self.coord_records)
        if self.ablation:
            out["filter_ablation"] = {
                name: {g: v["means"]["categories"][name]
                       for g, v in aggregate(self.ablation_records[name], [name], names, {g: "categories" for g in GROUPS}).items()}
                for name, _ in self.ablation}
        return out

    def csv_records(self) -> list[dict]:
        """metrics.csv's rows: every (model, method) against each ground-truth point set."""
        return self.by_gt["points_1024"] + self.records if len(self.gt_points) > 1 else self.records
