"""The method on the test models, in the paper's tables (:func:`evaluate`; the command line:
``python -m recon evaluate``, :mod:`recon.commands.evaluate`).

For every model of the chosen split (``test`` by default) the input view
``--view`` (0 by default: the paper evaluates one view per test object) is
reconstructed (:class:`recon.infer.Reconstructor`) and each cloud is compared
with the model's ground-truth ``points`` by :func:`recon.metrics.evaluate_cloud`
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
is tabulated per category (``coord_error`` in the CSV). Every report times the
evaluation per model (``timing``).

"mean" rows are the mean over categories of the per-category means (each
category weighs the same, as in the paper); ``mean_models`` in the JSON is the
mean over models. An empty predicted cloud has no Chamfer distance: it is left
out of the CD means, counted in ``n_empty``, and scores 0 in the F-score means.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import math
import time
from pathlib import Path

import numpy as np

from dataclasses import dataclass

from common.files import atomic_json, atomic_path, atomic_write, check_folder, check_writable
from common.options import option

from . import metrics
from .cli import device_option, u_option
from .fusion import FusionConfig
from .infer import InputError, Reconstructor, fusion_for_resolution, oracle as fuse_oracle
from common.plain import to_plain
from common.progress import Progress, check_every, progress_option
from common.tables import markdown_table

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
GROUPS = ("seen", "unseen", "other")
#: Section titles of the groups in metrics.md.
GROUP_TITLES = {"seen": "seen categories", "unseen": "unseen categories", "other": "other categories"}


def _metric_names(thresholds) -> list[str]:
    names = ["cd", "cd_icp", "cd_sq", "cd_sq_icp"]
    names += [f"f@{t:g}" for t in thresholds] + [f"f_icp@{t:g}" for t in thresholds]
    return names + ["n_pred"]


def _nanmean(values) -> float | None:
    a = np.asarray([v for v in values if v is not None], dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def _summarise(records: list[dict], names: list[str]) -> dict:
    """Mean of each metric over ``records`` (None where no finite value), ``n``, ``n_empty``."""
    out = {n: _nanmean(r[n] for r in records) for n in names}
    out["n"] = len(records)
    out["n_empty"] = int(sum(bool(r["empty_pred"]) for r in records))
    return out


def _group_of(category: str, cats) -> str:
    """``seen`` / ``unseen`` / ``other`` from a manifest's categories: a {seen, unseen} mapping,
    or a plain list (all seen)."""
    if isinstance(cats, (list, tuple)):
        cats = {"seen": list(cats)}
    cats = cats or {}
    if category in (cats.get("seen") or []):
        return "seen"
    if category in (cats.get("unseen") or []):
        return "unseen"
    return "other"


def _by_group(records: list[dict]):
    """``(group, its records, its sorted categories)`` for each of :data:`GROUPS` that has records."""
    for g in GROUPS:
        rg = [r for r in records if r["group"] == g]
        if rg:
            yield g, rg, sorted({r["category"] for r in rg})


def aggregate(records: list[dict], methods: list[str], names: list[str]) -> dict:
    """Per group, category and method figures of per-model ``records`` (see the module docstring).

    Returns ``{group: {"categories": {cat: {method: figures}}, "mean": {method: figures},
    "mean_models": {method: figures}}}`` for the groups that have models.
    """
    out = {}
    for g, rg, cats in _by_group(records):
        per_cat = {c: {m: _summarise([r for r in rg if r["category"] == c and r["method"] == m], names)
                       for m in methods} for c in cats}
        mean = {}
        for m in methods:
            fig = {n: _nanmean(per_cat[c][m][n] for c in cats) for n in names}
            fig["n"] = sum(per_cat[c][m]["n"] for c in cats)
            fig["n_empty"] = sum(per_cat[c][m]["n_empty"] for c in cats)
            fig["n_categories"] = len(cats)
            mean[m] = fig
        out[g] = {"categories": per_cat, "mean": mean,
                  "mean_models": {m: _summarise([r for r in rg if r["method"] == m], names) for m in methods}}
    return out


# ----------------------------------------------------------------------------
# Markdown


def format_figure(x, scale=1.0, digits=2) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x * scale:.{digits}f}"


def _cell(fig: dict, key: str, icp: bool, scale=1.0, digits=2) -> str:
    base = format_figure(fig.get(key), scale, digits)
    if not icp:
        return base
    k = key.replace("f@", "f_icp@") if key.startswith("f@") else key + "_icp"
    return f"{base} ({format_figure(fig.get(k), scale, digits)})"


def _table(group: dict, methods: list[str], key: str, icp: bool, scale=1.0, digits=2) -> list[str]:
    rows = [(c, group["categories"][c]) for c in group["categories"]] + [("**mean**", group["mean"])]
    return markdown_table(["category", *methods],
                          [[name] + [_cell(figs[m], key, icp, scale, digits) for m in methods] for name, figs in rows])


def _gt_label(name: str, report: dict) -> str:
    return f"{report['gt_points'][name]:,} GT points"


def table3_markdown(report: dict) -> list[str]:
    """Table 3's layout: rows seen categories, mean-seen, unseen categories, mean-unseen; columns
    each method's CD x 100 before and after ICP for each ground-truth point count."""
    by_gt = report.get("groups_by_gt") or {}
    if not by_gt:
        return []
    methods = report["methods"]
    icp = report["settings"]["icp"]
    cols = [(g, m, k) for g in by_gt for m in methods for k in (("cd", "cd_icp") if icp else ("cd",))]
    head = ["category"] + [f"{m} {'ICP' if k == 'cd_icp' else 'CD'} ({report['gt_points'][g]:,})" for g, m, k in cols]
    rows = []
    for group in ("seen", "unseen"):
        cats = sorted(set().union(*[set(v.get(group, {}).get("categories", {})) for v in by_gt.values()]))
        if not cats:
            continue
        for c in cats + [f"**mean-{group}**"]:
            cells = [c]
            for g, m, k in cols:
                grp = by_gt[g].get(group, {})
                fig = grp.get("mean", {}) if c.startswith("**") else grp.get("categories", {}).get(c, {})
                cells.append(format_figure((fig.get(m) or {}).get(k)))
            rows.append(cells)
    return ["## Table 3 layout: Chamfer distance x 100 on the photographs", "",
            "CD before and after ICP, against 1,024 and 40,000 ground-truth points of each model "
            "(mean = mean over categories).", ""] + markdown_table(head, rows)


def coord_error_markdown(report: dict) -> list[str]:
    """The 2D-3D net's coordinate error on the inputs, per category (mean over models)."""
    ce = report.get("coord_error")
    if not ce:
        return []
    rows = []
    for group in GROUPS:
        if group not in ce:
            continue
        named = list(ce[group]["categories"].items()) + [(f"**mean-{group}**", ce[group]["mean"])]
        rows += [[c, fig["n"], format_figure(fig["coord_error"], digits=4), format_figure(fig["pixels"], digits=0)] for c, fig in named]
    return ["## 2D-3D net: coordinate error on the input views", "",
            "Mean distance (object units, bounding-box diagonal 1) of the predicted object coordinates to "
            "the aligned ground truth, over the pixels where the input mask and the ground-truth "
            "coord_mask both hold; mean = mean over categories.", ""] + markdown_table(
        ["category", "models", "coordinate error", "pixels compared (mean)"], rows)


def markdown(report: dict) -> str:
    """The ``metrics.md`` text of a report (the dict :func:`evaluate` returns)."""
    s = report["settings"]
    icp = s["icp"]
    methods = report["methods"]
    ab = " (after ICP in brackets)" if icp else ""
    t = report.get("timing")
    out = ["# Evaluation", "",
           f"- data: `{report['data']}`, split `{s['split']}`, input view {s['view']}, "
           f"{report['n_models']} models",
           "- runs: " + (", ".join(f"{k} `{v}`" for k, v in report["runs"].items()) or "none"),
           f"- oracle: {'yes' if s['oracle'] else 'no'}; ICP: {'yes' if icp else 'no'}; "
           f"U = {s['U']}; device: {s['device']}",
           "- fusion (effective, at the views' resolution): "
           + ", ".join(f"{k}={v}" for k, v in report["fusion_effective"].items()),
           "- Chamfer distance: mean Euclidean nearest-neighbour distance both ways, summed, x 100 "
           "(object frame, bounding-box diagonal 1). F-score x 100. mean = mean over categories."]
    if t:
        out.append(f"- time: {t['seconds_per_model']:.3f} s per model ({t['seconds']:.1f} s for {t['models']}; "
                   f"nets {t['reconstruct_seconds_per_model']:.3f} s, metrics {t['metrics_seconds_per_model']:.3f} s "
                   "per model)")
    out.append("")
    out += table3_markdown(report) + coord_error_markdown(report)
    for g, title in GROUP_TITLES.items():
        if g not in report["groups"]:
            continue
        grp = report["groups"][g]
        out += [f"## Chamfer distance x 100{ab}, {title}", ""] + _table(grp, methods, "cd", icp)
        empties = {m: grp["mean"][m]["n_empty"] for m in methods if grp["mean"][m]["n_empty"]}
        if empties:
            out += ["Empty predictions (left out of the CD means): "
                    + ", ".join(f"{m}: {n}" for m, n in empties.items()), ""]
    for t in s["thresholds"]:
        for g, title in GROUP_TITLES.items():
            if g in report["groups"]:
                out += [f"## F-score x 100 at {t:g}{ab}, {title}", ""]
                out += _table(report["groups"][g], methods, f"f@{t:g}", icp, scale=100.0, digits=1)
    if report.get("filter_ablation"):
        out += _ablation_markdown(report["filter_ablation"], icp, s["thresholds"])
    return "\n".join(out) + "\n"


def _ablation_markdown(abl: dict, icp: bool, thresholds) -> list[str]:
    groups = [g for g in GROUPS if any(g in v for v in abl.values())]
    t = 0.01 if 0.01 in thresholds else thresholds[0]
    head = ["filters", "points"]
    for g in groups:
        head += [f"CD {g}" + (" (ICP)" if icp else ""), f"F@{t:g} {g}"]
    rows = []
    for name, per_group in abl.items():
        n = _nanmean(per_group[g]["n_pred"] for g in groups if g in per_group)
        cells = [name, format_figure(n, digits=0)]
        for g in groups:
            fig = per_group.get(g, {})
            cells += [_cell(fig, "cd", icp), format_figure(fig.get(f"f@{t:g}"), 100.0, 1)]
        rows.append(cells)
    return ["## Filter ablation on the ground-truth views (oracle)", "",
            "Mean over categories; points: mean fused points per model.", ""] + markdown_table(head, rows)


# ----------------------------------------------------------------------------
# the evaluation


@dataclass(kw_only=True)
class EvaluateOptions:
    """The options of ``python -m recon evaluate``: arguments of :func:`evaluate`, whose defaults
    they give."""

    data: str = option(help="model build folder (manifest.yaml + shards)")
    runs: list[str] = option(default_factory=list, nargs="*",
                             help="run folders (coord, mdcn, mtdcn; kinds read from them)")
    out: str = option(help="report folder (metrics.md, metrics.csv, metrics.json)")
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


_D = EvaluateOptions


def evaluate(data, runs=(), out=None, oracle: bool = _D.oracle, split: str = _D.split, limit: int | None = _D.limit,
             icp: bool = _D.icp, view: int = _D.view, device=_D.device, batch_size: int = _D.batch_size,
             fusion: FusionConfig | None = None, scale_fusion: bool = _D.scale_fusion,
             filter_ablation: bool = _D.filter_ablation, U: int = _D.U, thresholds=metrics.FSCORE_THRESHOLDS,
             progress: bool = _D.progress, icp_iterations: int = _D.icp_iterations,
             icp_sample: int = _D.icp_sample, progress_every: float = _D.progress_every) -> dict:
    """Evaluate runs (and/or the oracle) on the models of ``split`` of build folder ``data``.

    Args:
        data: model build folder (manifest.yaml + shards).
        runs: run folders (kinds read from their checkpoints; coord is required
            unless ``oracle``); any of coord, mdcn, mtdcn.
        out: report folder for metrics.md / .csv / .json (created); None: write nothing.
        oracle: also fuse the ground-truth views (method ``oracle``) and take ``P_d_gt``
            from the ground-truth coordinates.
        split: ``test`` (default), another split name, or ``all``.
        limit: evaluate only the first ``limit`` models of the split.
        icp: also report the figures after ICP alignment.
        view: input view of each model (default 0).
        device: torch device of the nets. batch_size: models per network call.
        fusion: filters at 256 x 256 (default: the paper's); ``scale_fusion`` rescales
            them to the data resolution (:func:`recon.infer.fusion_for_resolution`).
        filter_ablation: also fuse the ground-truth views with each filter combination
            of :data:`ABLATION`.
        U: sub-pixel buffer of the joint projection. thresholds: F-score thresholds.
        progress: show the progress (:class:`common.progress.Progress`: a tqdm bar on a
            terminal, else a log line every ``progress_every`` seconds).

    Returns:
        The report (the content of metrics.json): ``data``, ``runs``, ``settings``,
        ``fusion``, ``fusion_effective``, ``methods``, ``n_models``, ``models`` (keys),
        ``groups`` (:func:`aggregate`), ``filter_ablation`` (name -> group -> mean
        figures) when asked; plus ``records`` (per model and method), which is not
        written to the JSON (it is metrics.csv).
    """
    data, runs = _check_options(data, runs, out, oracle, filter_ablation, limit=limit, batch_size=batch_size, U=U,
                                icp_iterations=icp_iterations, icp_sample=icp_sample, view=view)
    fusion = FusionConfig() if fusion is None else fusion
    progress_every = check_every(progress_every)
    thresholds = tuple(float(t) for t in thresholds)
    rows, n = _model_rows(data, split, limit, view)
    kw = dict(device=device, fusion=fusion, U=U, K=rows.K, extrinsics=rows.view_extrinsic,
              scale_fusion=scale_fusion)
    rec = Reconstructor.from_runs(runs, **kw) if runs else Reconstructor(**kw)
    if runs and "coord" not in rec.nets:
        raise InputError("--runs", "the runs must include a coord (2D-3D) run")
    methods = list(rec.methods) + (["oracle", "P_d_gt"] if oracle else [])
    gt_points = _gt_points(rows.index)
    ablation = [(name, dataclasses.replace(fusion, **chg)) for name, chg in ABLATION] if filter_ablation else []
    tally = _Tally([m for m in TABLE_ORDER if m in methods], gt_points, view,
                   rows.index.manifest.get("categories") or {},
                   dict(icp=icp, thresholds=thresholds, icp_sample=icp_sample, icp_iterations=icp_iterations),
                   coord_error=bool(runs) and rows.index.column_shape("coord") is not None
                   and "points_1024" in gt_points,
                   ablation=ablation, ablation_views=(rows.K, rows.view_extrinsic, scale_fusion))
    width, timing = _score_models(rows, n, tally.columns(oracle), batch_size, rec, tally, oracle,
                                  (progress, progress_every))
    report = {
        "data": str(data.resolve()),
        "runs": {k: str(Path(v).resolve()) for k, v in rec.runs.items()},
        "settings": {"split": split, "view": view, "limit": limit, "icp": icp, "oracle": oracle,
                     "icp_iterations": icp_iterations, "icp_sample": icp_sample,
                     "U": U, "device": str(rec.device), "scale_fusion": scale_fusion,
                     "thresholds": list(thresholds), "batch_size": batch_size,
                     "bn_mode": "eval (running statistics)"},
        "fusion": dataclasses.asdict(fusion),
        "fusion_effective": dataclasses.asdict(rec.fusion_config(width) if width else fusion),
        "methods": tally.methods,
        "n_models": n,
        "models": tally.keys,
    }
    names = _metric_names(thresholds)
    figures = tally.figures(names)
    report.update(groups=figures.pop("groups"), gt_points=figures.pop("gt_points"), timing=timing, **figures)
    if out is not None:
        write_report(report, tally.csv_records(), out, names)
    report["records"] = tally.records
    return report


def _check_options(data, runs, out, oracle, filter_ablation, **counts):
    """``(data folder, run folders as str)`` once the folders and the integer options
    (``counts``: option name with ``_`` for ``-`` -> value) are checked."""
    data = check_folder(data, what="data folder")
    if not (data / "manifest.yaml").is_file():
        raise InputError(data, "has no manifest.yaml (not a built dataset)")
    if out is not None:
        check_writable(out)
    for name, v in counts.items():
        lo = 0 if name == "view" else 1
        if v is not None and (int(v) != v or v < lo):
            raise InputError("--" + name.replace("_", "-"), f"must be an integer >= {lo}, got {v}")
    runs = [str(r) for r in (runs or [])]
    if not runs and not oracle and not filter_ablation:
        raise InputError("--runs", "give --runs (at least a coord run) or --oracle")
    return data, runs


def _model_rows(data, split: str, limit, view: int):
    """``(the split's ModelRows, the number of models to evaluate)``."""
    from .data import ModelRows

    rows = ModelRows(data, None if split == "all" else split)
    if len(rows) == 0:
        raise InputError("--split", f"{data} has no models in split {split!r}")
    if not 0 <= view < rows.n_views:
        raise InputError("--view", f"{view} is out of range: the models of {data} have {rows.n_views} input views")
    return rows, len(rows) if limit is None else max(0, min(int(limit), len(rows)))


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
                 coord_error: bool, ablation: list, ablation_views: tuple):
        self.methods, self.gt_points, self.view, self.cats = methods, gt_points, view, cats
        self.metric_options = metric_options       # keyword arguments of metrics.evaluate_cloud
        self.coord_error = coord_error             # also score the predicted coordinates
        self.ablation = ablation                   # [(name, FusionConfig)] fused from the ground-truth views
        self.ablation_views = ablation_views       # (K, extrinsics, scale_fusion) of that fusion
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
        base = {"key": it["key"], "category": it["category"], "group": _group_of(it["category"], self.cats),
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
        done = []

        def figures(cloud, gt_name="points"):
            xyz = np.asarray(cloud)[:, :3]
            for x, g, f in done:
                if g == gt_name and x.shape == xyz.shape and np.array_equal(x, xyz):
                    return f
            f = metrics.evaluate_cloud(cloud, it[gt_name], **self.metric_options)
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
        out = {"groups": aggregate([r for r in self.records if r["method"] in self.methods], self.methods, names),
               "gt_points": dict(self.gt_points)}
        if len(self.gt_points) > 1:
            out["groups_by_gt"] = {g: aggregate(self.by_gt[g], self.methods, names) for g in self.gt_points}
        if self.coord_records:
            out["coord_error"] = _coord_summary(self.coord_records)
        if self.ablation:
            out["filter_ablation"] = {
                name: {g: v["mean"][name] for g, v in aggregate(self.ablation_records[name], [name], names).items()}
                for name, _ in self.ablation}
        return out

    def csv_records(self) -> list[dict]:
        """metrics.csv's rows: every (model, method) against each ground-truth point set."""
        return self.by_gt["points_1024"] + self.records if len(self.gt_points) > 1 else self.records


def _coord_summary(records: list[dict]) -> dict:
    """Per group: per-category and mean (over categories) coordinate error and pixel count."""
    out = {}
    for g, rg, cats in _by_group(records):
        per = {c: {"coord_error": _nanmean(r["coord_error"] for r in rg if r["category"] == c),
                   "pixels": _nanmean(r["pixels"] for r in rg if r["category"] == c),
                   "n": sum(r["category"] == c for r in rg)} for c in cats}
        out[g] = {"categories": per,
                  "mean": {"coord_error": _nanmean(per[c]["coord_error"] for c in cats),
                           "pixels": _nanmean(per[c]["pixels"] for c in cats), "n": len(rg)}}
    return out


def write_report(report: dict, records: list[dict], out, names: list[str] | None = None) -> list[Path]:
    """Write metrics.md, metrics.csv, metrics.json of a report into folder ``out``; return the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = names or _metric_names(report["settings"]["thresholds"])
    paths = [out / "metrics.md", out / "metrics.csv", out / "metrics.json"]
    atomic_write(paths[0], markdown(report))
    fields = ["key", "category", "group", "split", "view", "method", "gt_points", "n_gt", "empty_pred"] + names
    if any("coord_error" in r for r in records):
        fields.append("coord_error")
    with atomic_path(paths[1]) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()})
    body = {k: v for k, v in report.items() if k not in ("records", "gt_records")}
    # metrics.json last: a pipeline takes its presence as "this evaluation is done"
    atomic_json(paths[2], to_plain(body, unknown="keep", non_finite="none"), indent=1, sort_keys=False, allow_nan=False)
    return paths
