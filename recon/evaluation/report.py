"""The report of an evaluation (:mod:`recon.evaluation.scoring`): the per-category figures of the
per-model records (:func:`aggregate`: per category, and the group's mean rows of the kind the paper
prints and of the other kind, :mod:`recon.evaluation.means`), the
``metrics.md`` text (:func:`markdown`: the paper's tables, Table 3's layout on a Pix3D build, the
coordinate error, the filter ablation) and the files written (:func:`write_report`:
``metrics.md``, ``metrics.csv``, ``metrics.json``)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from common.files import atomic_json, atomic_path, atomic_write
from common.plain import to_plain
from common.tables import markdown_table
from recon.evaluation.means import mean_kind, mean_label, other_kind, table_mean


GROUPS = ("seen", "unseen", "other")


#: Section titles of the groups in metrics.md.
GROUP_TITLES = {"seen": "seen categories", "unseen": "unseen categories", "other": "other categories"}


def metric_names(thresholds) -> list[str]:
    names = ["cd", "cd_icp", "cd_sq", "cd_sq_icp"]
    names += [f"f@{t:g}" for t in thresholds] + [f"f_icp@{t:g}" for t in thresholds]
    return names + ["n_pred"]


def _nanmean(values) -> float | None:
    a = np.asarray([v for v in values if v is not None], dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def _finite_count(values) -> int:
    a = np.asarray([v for v in values if v is not None], dtype=np.float64)
    return int(np.isfinite(a).sum())


def _summarise(records: list[dict], names: list[str]) -> dict:
    """Mean of each metric over ``records`` (None where no finite value), ``n``, ``n_empty``."""
    out = {n: _nanmean(r[n] for r in records) for n in names}
    out["n"] = len(records)
    out["n_empty"] = int(sum(bool(r["empty_pred"]) for r in records))
    return out


def group_of(category: str, cats) -> str:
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


def _group_means(per_cat: dict, finite: dict, methods, names, kind: str, counts: dict | None) -> dict:
    """The mean row of each method, of ``kind`` (:func:`recon.evaluation.means.table_mean`): over
    categories, or weighted by ``counts`` (category -> models), or else by the models with a
    figure in each category (``finite``: (category, method, name) -> count; the mean over the
    evaluated models)."""
    mean = {}
    for m in methods:
        fig = {}
        for n in names:
            w = None if kind == "categories" else counts or {c: finite[c, m, n] for c in per_cat}
            fig[n] = table_mean({c: per_cat[c][m][n] for c in per_cat}, kind, w)
        fig["n"] = sum(per_cat[c][m]["n"] for c in per_cat)
        fig["n_empty"] = sum(per_cat[c][m]["n_empty"] for c in per_cat)
        fig["n_categories"] = len(per_cat)
        fig["mean_kind"] = kind
        mean[m] = fig
    return mean


def aggregate(records: list[dict], methods: list[str], names: list[str], kinds: dict | None = None,
              weights: dict | None = None) -> dict:
    """Per group, category and method figures of per-model ``records``, and the group's mean rows.

    ``kinds``: group -> the kind of its mean row (:data:`recon.evaluation.means.MEAN_KINDS`;
    default :func:`recon.evaluation.means.mean_kind` of a ShapeNet build: over models for seen
    categories, over categories for unseen ones); ``weights``: group -> category -> count for a
    mean over models or images (default: the models evaluated; e.g. the 3D-R2N2 test counts).

    Returns ``{group: {"categories": {cat: {method: figures}}, "mean_kind": kind, "mean": {method:
    figures} (of that kind), "means": {kind: {method: figures}} (that kind and the other,
    :func:`recon.evaluation.means.other_kind`), "weights": counts or None}}`` for the groups that
    have models.
    """
    out = {}
    for g, rg, cats in _by_group(records):
        kind = (kinds or {}).get(g) or mean_kind(g, None)
        counts = (weights or {}).get(g)
        per_cat, finite = {}, {}
        for c in cats:
            per_cat[c] = {}
            for m in methods:
                rs = [r for r in rg if r["category"] == c and r["method"] == m]
                per_cat[c][m] = _summarise(rs, names)
                finite.update({(c, m, n): _finite_count(r[n] for r in rs) for n in names})
        means = {k: _group_means(per_cat, finite, methods, names, k, counts) for k in (kind, other_kind(kind))}
        out[g] = {"categories": per_cat, "mean_kind": kind, "mean": means[kind], "means": means,
                  "weights": dict(counts) if counts else None}
    return out


def format_figure(x, scale=1.0, digits=2) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x * scale:.{digits}f}"


def _cell(fig: dict, key: str, icp: bool, scale=1.0, digits=2) -> str:
    base = format_figure(fig.get(key), scale, digits)
    if not icp:
        return base
    k = key.replace("f@", "f_icp@") if key.startswith("f@") else key + "_icp"
    return f"{base} ({format_figure(fig.get(k), scale, digits)})"


def _table(group: dict, methods: list[str], key: str, icp: bool, scale=1.0, digits=2) -> list[str]:
    rows = [(c, group["categories"][c]) for c in group["categories"]] + _mean_rows(group)
    return markdown_table(["category", *methods],
                          [[name] + [_cell(figs[m], key, icp, scale, digits) for m in methods] for name, figs in rows])


def _mean_rows(group: dict, head: str = "mean") -> list[tuple[str, dict]]:
    """``(name, figures)`` of a group's mean rows: the paper's kind in bold, then the other kind
    (an older report: its one mean)."""
    kind = group.get("mean_kind")
    rows = [(f"**{mean_label(kind, head)}**", group["mean"])]
    for k, figs in (group.get("means") or {}).items():
        if k != kind:
            rows.append((mean_label(k, head), figs))
    return rows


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
        first = next(iter(by_gt.values())).get(group, {})
        names = cats + [name for name, _ in _mean_rows(first, f"mean-{group}")]
        for c in names:
            cells = [c]
            for g, m, k in cols:
                grp = by_gt[g].get(group, {})
                means = dict(_mean_rows(grp, f"mean-{group}")) if grp else {}
                fig = means.get(c, {}) if c not in cats else grp.get("categories", {}).get(c, {})
                cells.append(format_figure((fig.get(m) or {}).get(k)))
            rows.append(cells)
    return ["## Table 3 layout: Chamfer distance x 100 on the photographs", "",
            "CD before and after ICP, against 1,024 and 40,000 ground-truth points of each model. "
            "The bold mean rows are the paper's: the mean over images (each photograph weighs the same); "
            "the mean over categories beside them.", ""] + markdown_table(head, rows)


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
           "(object frame, bounding-box diagonal 1). F-score x 100.",
           "- mean rows: " + _means_text(report)]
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


def _means_text(report: dict) -> str:
    """What the bold mean row of each group's tables is (the paper's kind) and its weights."""
    parts = []
    for g, grp in report["groups"].items():
        kind = grp.get("mean_kind")
        w = " (categories weighted by the 3D-R2N2 test split's model counts)" if grp.get("weights") else ""
        parts.append(f"{GROUP_TITLES[g]}: {mean_label(kind)}{w}")
    return ("; ".join(parts) + "; the other mean in the row below, not bold.") if parts else "none"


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


def coord_summary(records: list[dict]) -> dict:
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
    names = names or metric_names(report["settings"]["thresholds"])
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
