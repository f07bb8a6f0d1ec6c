"""``python -m recon evaluate``: the method on the test models, in the paper's tables.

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
from pathlib import Path

import numpy as np

from datagen.errors import ArgumentParser, int_in, run_command
from datagen.files import atomic_json, atomic_path, atomic_write, check_folder, check_writable

from . import metrics
from .geometry import MAX_U
from .fusion import FusionConfig
from .infer import InputError, Reconstructor, fusion_for_resolution, oracle as fuse_oracle, resolve_device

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


def aggregate(records: list[dict], methods: list[str], names: list[str]) -> dict:
    """Per group, category and method figures of per-model ``records`` (see the module docstring).

    Returns ``{group: {"categories": {cat: {method: figures}}, "mean": {method: figures},
    "mean_models": {method: figures}}}`` for the groups that have models.
    """
    out = {}
    for g in GROUPS:
        rg = [r for r in records if r["group"] == g]
        if not rg:
            continue
        cats = sorted({r["category"] for r in rg})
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


def _fmt(x, scale=1.0, digits=2) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x * scale:.{digits}f}"


def _cell(fig: dict, key: str, icp: bool, scale=1.0, digits=2) -> str:
    base = _fmt(fig.get(key), scale, digits)
    if not icp:
        return base
    k = key.replace("f@", "f_icp@") if key.startswith("f@") else key + "_icp"
    return f"{base} ({_fmt(fig.get(k), scale, digits)})"


def _table(group: dict, methods: list[str], key: str, icp: bool, scale=1.0, digits=2) -> list[str]:
    lines = ["| category | " + " | ".join(methods) + " |", "|---" * (len(methods) + 1) + "|"]
    rows = [(c, group["categories"][c]) for c in group["categories"]] + [("**mean**", group["mean"])]
    for name, figs in rows:
        lines.append(f"| {name} | " + " | ".join(_cell(figs[m], key, icp, scale, digits) for m in methods) + " |")
    return lines


def markdown(report: dict) -> str:
    """The ``metrics.md`` text of a report (the dict :func:`evaluate` returns)."""
    s = report["settings"]
    icp = s["icp"]
    methods = report["methods"]
    ab = " (after ICP in brackets)" if icp else ""
    out = ["# Evaluation", "",
           f"- data: `{report['data']}`, split `{s['split']}`, input view {s['view']}, "
           f"{report['n_models']} models",
           "- runs: " + (", ".join(f"{k} `{v}`" for k, v in report["runs"].items()) or "none"),
           f"- oracle: {'yes' if s['oracle'] else 'no'}; ICP: {'yes' if icp else 'no'}; "
           f"U = {s['U']}; device: {s['device']}",
           "- fusion (effective, at the views' resolution): "
           + ", ".join(f"{k}={v}" for k, v in report["fusion_effective"].items()),
           "- Chamfer distance: mean Euclidean nearest-neighbour distance both ways, summed, x 100 "
           "(object frame, bounding-box diagonal 1). F-score x 100. mean = mean over categories.",
           ""]
    for g, title in (("seen", "seen categories"), ("unseen", "unseen categories"), ("other", "other categories")):
        if g not in report["groups"]:
            continue
        grp = report["groups"][g]
        out += [f"## Chamfer distance x 100{ab}, {title}", ""] + _table(grp, methods, "cd", icp) + [""]
        empties = {m: grp["mean"][m]["n_empty"] for m in methods if grp["mean"][m]["n_empty"]}
        if empties:
            out += ["Empty predictions (left out of the CD means): "
                    + ", ".join(f"{m}: {n}" for m, n in empties.items()), ""]
    for t in s["thresholds"]:
        for g, title in (("seen", "seen categories"), ("unseen", "unseen categories"),
                         ("other", "other categories")):
            if g in report["groups"]:
                out += [f"## F-score x 100 at {t:g}{ab}, {title}", ""]
                out += _table(report["groups"][g], methods, f"f@{t:g}", icp, scale=100.0, digits=1) + [""]
    if report.get("filter_ablation"):
        out += _ablation_markdown(report["filter_ablation"], icp, s["thresholds"])
    return "\n".join(out) + "\n"


def _ablation_markdown(abl: dict, icp: bool, thresholds) -> list[str]:
    groups = [g for g in GROUPS if any(g in v for v in abl.values())]
    t = 0.01 if 0.01 in thresholds else thresholds[0]
    head = ["filters", "points"]
    for g in groups:
        head += [f"CD {g}" + (" (ICP)" if icp else ""), f"F@{t:g} {g}"]
    lines = ["## Filter ablation on the ground-truth views (oracle)", "",
             "Mean over categories; points: mean fused points per model.", "",
             "| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for name, per_group in abl.items():
        n = _nanmean(per_group[g]["n_pred"] for g in groups if g in per_group)
        cells = [name, _fmt(n, digits=0)]
        for g in groups:
            fig = per_group.get(g, {})
            cells += [_cell(fig, "cd", icp), _fmt(fig.get(f"f@{t:g}"), 100.0, 1)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


# ----------------------------------------------------------------------------
# the evaluation


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def evaluate(data, runs=(), out=None, oracle: bool = False, split: str = "test", limit: int | None = None,
             icp: bool = True, view: int = 0, device="cpu", batch_size: int = 8,
             fusion: FusionConfig | None = None, scale_fusion: bool = True, filter_ablation: bool = False,
             U: int = 5, thresholds=metrics.FSCORE_THRESHOLDS, progress: bool = True,
             icp_iterations: int = 1000, icp_sample: int = 6000) -> dict:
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
        progress: show a tqdm bar.

    Returns:
        The report (the content of metrics.json): ``data``, ``runs``, ``settings``,
        ``fusion``, ``fusion_effective``, ``methods``, ``n_models``, ``models`` (keys),
        ``groups`` (:func:`aggregate`), ``filter_ablation`` (name -> group -> mean
        figures) when asked; plus ``records`` (per model and method), which is not
        written to the JSON (it is metrics.csv).
    """
    from tqdm import tqdm

    from .data import ModelRows

    data = check_folder(data, what="data folder")
    if not (data / "manifest.yaml").is_file():
        raise InputError(data, "has no manifest.yaml (not a built dataset)")
    if out is not None:
        check_writable(out)
    for name, v, lo in (("--limit", limit, 1), ("--batch-size", batch_size, 1), ("--U", U, 1),
                        ("--icp-iterations", icp_iterations, 1), ("--icp-sample", icp_sample, 1),
                        ("--view", view, 0)):
        if v is not None and (int(v) != v or v < lo):
            raise InputError(name, f"must be an integer >= {lo}, got {v}")
    runs = [str(r) for r in (runs or [])]
    if not runs and not oracle and not filter_ablation:
        raise InputError("--runs", "give --runs (at least a coord run) or --oracle")
    fusion = FusionConfig() if fusion is None else fusion
    thresholds = tuple(float(t) for t in thresholds)
    rows = ModelRows(data, None if split == "all" else split)
    if len(rows) == 0:
        raise InputError("--split", f"{data} has no models in split {split!r}")
    n = len(rows) if limit is None else max(0, min(int(limit), len(rows)))
    n_views = rows.n_views
    if not 0 <= view < n_views:
        raise InputError("--view", f"{view} is out of range: the models of {data} have {n_views} input views")
    K, E = rows.K, rows.view_extrinsic
    rec = Reconstructor.from_runs(runs, device=device, fusion=fusion, U=U, K=K, extrinsics=E,
                                  scale_fusion=scale_fusion) if runs \
        else Reconstructor(device=device, fusion=fusion, U=U, K=K, extrinsics=E, scale_fusion=scale_fusion)
    if runs and "coord" not in rec.nets:
        raise InputError("--runs", "the runs must include a coord (2D-3D) run")
    methods = list(rec.methods) + (["oracle", "P_d_gt"] if oracle else [])
    methods = [m for m in TABLE_ORDER if m in methods]
    cats = rows.index.manifest.get("categories") or {}
    names = _metric_names(thresholds)
    width = None
    ablation_cfgs = [(name, dataclasses.replace(fusion, **chg)) for name, chg in ABLATION]

    cols = ["rgb", "mask", "points"]
    if oracle or filter_ablation:
        cols += ["view_depth", "view_texture"]
    if oracle:
        cols += ["coord", "coord_mask"]
    records: list[dict] = []
    abl_records: dict[str, list[dict]] = {name: [] for name, _ in ablation_cfgs}
    keys = []
    bar = tqdm(total=n, desc="evaluate", unit="model", disable=not progress)
    for start in range(0, n, max(1, int(batch_size))):
        items = [rows.read(i, cols) for i in range(start, min(n, start + batch_size))]
        width = items[0]["rgb"].shape[2]
        clouds = [dict() for _ in items]
        if runs:
            rgb = np.stack([it["rgb"][view] for it in items])
            mask = np.stack([it["mask"][view] for it in items]).astype(bool)
            for c, r in zip(clouds, rec.reconstruct_batch(rgb, mask)):
                c.update({m: r[m] for m in rec.methods})
        for c, it in zip(clouds, items):
            if oracle:
                c["oracle"] = rec.oracle(it["view_depth"], it["view_texture"])
                cm = it["coord_mask"][view].astype(bool)
                c["P_d_gt"] = it["coord"][view].astype(np.float32)[cm]
            base = {"key": it["key"], "category": it["category"], "group": _group_of(it["category"], cats),
                    "split": it["split"], "view": view}
            keys.append(it["key"])
            gt = it["points"]
            # The figures depend on the geometry only, so a cloud whose xyz was already
            # evaluated for this model reuses them: S_d is S_d+t without colour, and the
            # ablation's default filters give the oracle's cloud again.
            done = []

            def figures(cloud):
                xyz = np.asarray(cloud)[:, :3]
                for x, f in done:
                    if x.shape == xyz.shape and np.array_equal(x, xyz):
                        return f
                f = metrics.evaluate_cloud(cloud, gt, icp=icp, thresholds=thresholds, icp_sample=icp_sample,
                                           icp_iterations=icp_iterations)
                done.append((xyz, f))
                return f

            for m in methods:
                records.append({**base, "method": m, **figures(c[m])})
            if filter_ablation:
                for name, cfg in ablation_cfgs:
                    eff = fusion_for_resolution(cfg, width) if scale_fusion else cfg
                    fig = figures(fuse_oracle(it["view_depth"], it["view_texture"], K, E, eff))
                    abl_records[name].append({**base, "method": name, **fig})
                    records.append({**base, "method": f"oracle/{name}", **fig})
        bar.update(len(items))
    bar.close()

    groups = aggregate([r for r in records if r["method"] in methods], methods, names)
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
        "methods": methods,
        "n_models": n,
        "models": keys,
        "groups": groups,
    }
    if filter_ablation:
        report["filter_ablation"] = {
            name: {g: v["mean"][name] for g, v in aggregate(abl_records[name], [name], names).items()}
            for name, _ in ablation_cfgs}
    if out is not None:
        write_report(report, records, out, names)
    report["records"] = records
    return report


def write_report(report: dict, records: list[dict], out, names: list[str] | None = None) -> list[Path]:
    """Write metrics.md, metrics.csv, metrics.json of a report into folder ``out``; return the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = names or _metric_names(report["settings"]["thresholds"])
    paths = [out / "metrics.md", out / "metrics.csv", out / "metrics.json"]
    atomic_write(paths[0], markdown(report))
    fields = ["key", "category", "group", "split", "view", "method", "n_gt", "empty_pred"] + names
    with atomic_path(paths[1]) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()})
    body = {k: v for k, v in report.items() if k != "records"}
    # metrics.json last: a pipeline takes its presence as "this evaluation is done"
    atomic_json(paths[2], _json_safe(body), indent=1, sort_keys=False, allow_nan=False)
    return paths


# ----------------------------------------------------------------------------
# command line


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="python -m recon evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="model build folder (manifest.yaml + shards)")
    p.add_argument("--runs", nargs="*", default=[], help="run folders (coord, mdcn, mtdcn; kinds read from them)")
    p.add_argument("--out", required=True, help="report folder (metrics.md, metrics.csv, metrics.json)")
    p.add_argument("--oracle", action="store_true", help="also fuse the ground-truth views (no runs needed)")
    p.add_argument("--filter-ablation", action="store_true",
                   help="table of what each fusion filter does on the ground-truth views")
    p.add_argument("--split", default="test", help="split to evaluate, or 'all' (default test)")
    p.add_argument("--limit", type=int_in(1), help="evaluate only the first N models")
    p.add_argument("--no-icp", action="store_true", help="skip the ICP-aligned figures")
    p.add_argument("--icp-iterations", type=int_in(1, 100_000), default=1000,
                   help="ICP iteration cap (default 1000, the authors' evaluation)")
    p.add_argument("--icp-sample", type=int_in(1, 10**7), default=6000,
                   help="points per cloud used by ICP (default 6000)")
    p.add_argument("--view", type=int_in(0, 1023), default=0, help="input view of each model (default 0)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto (default cpu)")
    p.add_argument("--batch-size", type=int_in(1, 4096), default=8, help="models per network call (default 8)")
    p.add_argument("--U", type=int_in(1, MAX_U), default=5, help="sub-pixel buffer of the joint projection (default 5)")
    p.add_argument("--no-fusion-scaling", action="store_true",
                   help="use the paper's 256 x 256 filter sizes at any resolution")
    p.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
    return p


def main(argv=None) -> int:
    """Entry point of ``python -m recon evaluate``: expected failures are one line, exit status 2."""
    return run_command(_main, argv)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    resolve_device(args.device, "--device")
    report = evaluate(args.data, args.runs, args.out, oracle=args.oracle, split=args.split,
                      limit=args.limit, icp=not args.no_icp, view=args.view, device=args.device,
                      batch_size=args.batch_size, scale_fusion=not args.no_fusion_scaling,
                      filter_ablation=args.filter_ablation, U=args.U, progress=not args.quiet,
                      icp_iterations=args.icp_iterations, icp_sample=args.icp_sample)
    print(f"evaluate: {report['n_models']} models, methods {', '.join(report['methods']) or 'none'}"
          + (" + filter ablation" if args.filter_ablation else "") + f" -> {args.out}")
    for g, grp in report["groups"].items():
        print(f"  {g:7s} CD x100 (mean over categories): " + ", ".join(
            f"{m} {_fmt(grp['mean'][m]['cd'])}" for m in report["methods"]))
    return 0
