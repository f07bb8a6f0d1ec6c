"""The report a person reads: ``OUT/report.md`` and ``OUT/report_*.png`` from a pipeline folder.

:func:`write_report` reads the artefacts of a pipeline output folder (the layout
the demo writes, which every task folder of the paper pipeline shares)::

    OUT/data/            the built dataset (manifest.yaml + shards)
    OUT/data-unseen/     optional second build of unseen categories (paper task A)
    OUT/runs/<name>/     training runs: config.json, loss.csv, model.ckpt
    OUT/stage2/          stage-2 folder; its manifest.yaml has a ``gap`` section
    OUT/eval/            ``recon evaluate`` output (metrics.md / .csv / .json)
    OUT/eval-unseen/     optional, evaluation on OUT/data-unseen
    OUT/oracle/          ``recon evaluate --oracle`` output (and oracle-unseen/)
    OUT/predict/         example_<i>.npz with the arrays of a few test predictions
                         (pipelines.examples: EXAMPLE_KEYS)
    OUT/state.json       per step: status, seconds, peak RSS MB

and writes one markdown page with these sections: the dataset, training curves,
the per-category Chamfer tables (seen, unseen), the P_d against S_d+t ablation,
the oracle ceiling, the stage-2 gap, example reconstructions and the timings.
Every number on the page is read from those files; an artefact that is missing
gives a line starting with "Not available" instead of its section.

:func:`check_report` lists what is wrong with a written report (a referenced
picture missing or unreadable, a non-finite number in a table or in the JSON
artefacts); the pipelines' smoke tests expect an empty list.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import re
from pathlib import Path

import numpy as np

from common.files import atomic_path, atomic_write
from common.tables import markdown_table

from .examples import read_example

log = logging.getLogger(__name__)

#: run folders, in the order they are shown (others found under runs/ follow)
RUN_NAMES = ("coord_good", "coord_bad", "mdcn", "mtdcn")
#: dataset, evaluation and oracle folders, the first of each pair seen-and-unseen, the second unseen only
DATA_DIRS = ("data", "data-unseen")
EVAL_DIRS = ("eval", "eval-unseen")
ORACLE_DIRS = ("oracle", "oracle-unseen")
#: columns of the per-category tables (the paper's)
TABLE_METHODS = ("S_dt", "S_d+t", "S_d")
GROUP_TITLES = {"seen": "seen categories", "unseen": "unseen categories", "other": "other categories"}
#: mark of a table cell whose value was not finite (None in the JSON)
NON_FINITE = "n/a\u2020"
NON_FINITE_NOTE = "\u2020 no finite value (e.g. every prediction of the category was empty)."
#: views of the 8 fixed views shown in the example pictures
EXAMPLE_VIEWS = (0, 2, 4, 6)
TILE = 96


# ----------------------------------------------------------------------------
# small helpers


def _na(what: str, why: str) -> str:
    return f"Not available: {what} ({why})."


def _f(x, digits: int = 2) -> str:
    """A number for a table: fixed digits, :data:`NON_FINITE` for None / NaN / inf."""
    if x is None:
        return NON_FINITE
    try:
        v = float(x)
    except (TypeError, ValueError):
        return NON_FINITE
    return f"{v:.{digits}f}" if math.isfinite(v) else NON_FINITE


def _cd_cell(fig: dict | None) -> str:
    """``"CD (CD after ICP)"`` of a figures dict of recon.evaluation (CD already x 100)."""
    if not fig:
        return NON_FINITE
    cell = _f(fig.get("cd"))
    if "cd_icp" in fig:
        cell += f" ({_f(fig.get('cd_icp'))})"
    return cell


def _ratio(a, b) -> float | None:
    try:
        a, b = float(a), float(b)
    except (TypeError, ValueError):
        return None
    return a / b if math.isfinite(a) and math.isfinite(b) and b != 0 else None


def _duration(seconds) -> str:
    try:
        s = float(seconds)
    except (TypeError, ValueError):
        return "–"
    if not math.isfinite(s):
        return "–"
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.2f} h"


def _read_json(path: Path):
    """(object, None) of a JSON file, or (None, reason)."""
    if not path.is_file():
        return None, f"{path.name} not found in {path.parent}"
    try:
        return json.loads(path.read_text()), None
    except (OSError, ValueError) as e:
        return None, f"{path} is unreadable: {e}"


def _read_yaml(path: Path):
    from datagen.shards import load_yaml

    if not path.is_file():
        return None, f"{path.name} not found in {path.parent}"
    try:
        return load_yaml(path), None
    except Exception as e:  # a broken manifest is reported, not raised
        return None, f"{path} is unreadable: {e}"


def _save_png(img, path: Path) -> Path:
    from PIL import Image

    if not isinstance(img, Image.Image):
        img = Image.fromarray(np.ascontiguousarray(img))
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG")
    return path


# ----------------------------------------------------------------------------
# point pictures


#: the splat of :func:`render_points`: a 2 x 2 square, the point's pixel at its top left
SQUARE_2X2 = ((0, 1), (1, 0), (1, 1))


def render_points(points, extrinsic, res: int = 128, K=None, background=(255, 255, 255)) -> np.ndarray:
    """A picture of a coloured point cloud with a 2 x 2 splat and a z-test:
    :func:`common.pointview.render_points` with the splat :data:`SQUARE_2X2`, unshaded.

    Args:
        points: (N, 6) float xyz (object frame) + rgb in [0, 1], or (N, 3) (drawn grey).
        extrinsic: (4, 4) world-to-camera. res: image size in pixels.
        K: (3, 3) intrinsics, default ``common.camera.intrinsics(res)``.
        background: uint8 colour of empty pixels.

    Returns:
        (res, res, 3) uint8 image.
    """
    from common import pointview

    return pointview.render_points(points, extrinsic, res, K, splat=SQUARE_2X2, background=background)


def _cloud_picture(points, extrinsic, res: int = 128) -> np.ndarray:
    """The report's picture of a cloud: a disc splat of radius 1 and depth shading."""
    from common import pointview

    return pointview.render_points(points, extrinsic, res, splat=1, shade=True)


# ----------------------------------------------------------------------------
# artefact readers


def dataset_summary(folder) -> dict:
    """What a person needs to know about a built dataset folder (manifest + shards).

    Returns a dict: ``name``, ``description``, ``complete``, ``resolution``, ``views``,
    ``spp``, ``points``, ``U`` (None where not recorded), ``counts`` ({category: {split:
    n}} counted from the shards' ``category`` / ``split`` columns), ``group``
    ({category: "seen" | "unseen" | ""}), ``n_models``, ``bytes`` (shard files),
    ``failures`` (number of failed models) and ``keys`` ({category: [keys]}).
    """
    from datagen import shards

    folder = Path(folder)
    m = shards.read_manifest(folder)
    render = (m.get("config") or {}).get("render") or {}
    info = {"name": m.get("name"), "description": (m.get("description") or "").strip(),
            "complete": m.get("complete", True), "resolution": render.get("resolution"),
            "views": render.get("views"), "spp": render.get("spp"), "points": render.get("points"),
            "U": (render.get("gt") or {}).get("U", render.get("U")), "counts": {}, "keys": {},
            "failures": len(m.get("failures") or []), "bytes": 0}
    for s in m.get("shards") or []:
        path = folder / s["file"]
        if not path.is_file():
            continue
        info["bytes"] += path.stat().st_size
        with shards.open_shard(path) as f:
            cats = shards.decode_strings(f["category"][:])
            splits = shards.decode_strings(f["split"][:])
            keys = shards.decode_strings(f["key"][:])
            if info["resolution"] is None and "resolution" in f.attrs:
                info["resolution"] = int(f.attrs["resolution"])
            if info["views"] is None and "rgb" in f:
                info["views"] = int(f["rgb"].shape[1])
            if info["points"] is None and "points" in f:
                info["points"] = int(f["points"].shape[1])
            if info["U"] is None and "U" in f.attrs:
                info["U"] = int(f.attrs["U"])
        for c, sp, k in zip(cats, splits, keys):
            d = info["counts"].setdefault(c, {})
            d[sp] = d.get(sp, 0) + 1
            info["keys"].setdefault(c, []).append(k)
    cats = m.get("categories") or {}
    seen = set(cats.get("seen") or []) if isinstance(cats, dict) else set(cats)
    unseen = set(cats.get("unseen") or []) if isinstance(cats, dict) else set()
    info["group"] = {c: "seen" if c in seen else "unseen" if c in unseen else "" for c in info["counts"]}
    info["n_models"] = sum(sum(d.values()) for d in info["counts"].values())
    return info


def read_loss_csv(path) -> dict:
    """Rows of a run's loss.csv by scope: ``{"epoch": [...], "step": [...]}``, numbers as floats (None if empty)."""
    out: dict[str, list[dict]] = {"epoch": [], "step": []}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            rec = {}
            for k, v in row.items():
                if k == "scope":
                    rec[k] = v
                    continue
                try:
                    rec[k] = float(v) if v not in ("", None) else None
                except ValueError:
                    rec[k] = None
            out.setdefault(rec.get("scope") or "epoch", []).append(rec)
    return out


def load_evaluations(out: Path, dirs=EVAL_DIRS) -> tuple[dict, list[str], list[Path]]:
    """Groups of the metrics.json files under ``out/<dir>`` merged: (groups, methods, files read).

    ``groups`` is ``{group: {"categories": {cat: {method: figures}}, "mean": {method: figures}}}``
    as recon.evaluation writes it; a group found in two files is taken from the first.
    """
    groups: dict = {}
    methods: list[str] = []
    files = []
    for d in dirs:
        js, _ = _read_json(Path(out) / d / "metrics.json")
        if not isinstance(js, dict):
            continue
        files.append(Path(out) / d / "metrics.json")
        for m in js.get("methods") or []:
            if m not in methods:
                methods.append(m)
        for g, grp in (js.get("groups") or {}).items():
            if g not in groups and isinstance(grp, dict):
                groups[g] = grp
    return groups, methods, files


def _records_by_key(out: Path, dirs=EVAL_DIRS) -> dict:
    """{(key, method): row} of the metrics.csv files (per-model figures)."""
    rec = {}
    for d in dirs:
        p = Path(out) / d / "metrics.csv"
        if not p.is_file():
            continue
        with open(p, newline="") as f:
            for row in csv.DictReader(f):
                rec.setdefault((row.get("key"), row.get("method")), row)
    return rec


# ----------------------------------------------------------------------------
# sections


def _section_dataset(out: Path, n_examples: int) -> list[str]:
    from datagen.inspection import read_sample
    from common.pictures import sample_preview

    lines = ["## 1. Dataset", ""]
    for d in DATA_DIRS:
        folder = out / d
        if not (folder / "manifest.yaml").is_file():
            if d == DATA_DIRS[0]:
                lines += [_na("the dataset", f"{folder}/manifest.yaml not found"), ""]
            continue
        try:
            info = dataset_summary(folder)
        except Exception as e:
            lines += [_na(f"the dataset in `{d}/`", f"cannot read it: {type(e).__name__}: {e}"), ""]
            continue
        lines += [f"### `{d}/`: {info['name'] or 'dataset'}", ""]
        if info["description"]:
            lines += [info["description"], ""]

        def show(v):
            return "not recorded" if v is None else str(v)

        lines += [f"- {info['n_models']} models, {len(info['counts'])} categories, "
                  f"{info['bytes'] / 1e6:.1f} MB of shards "
                  f"({info['bytes'] / max(info['n_models'], 1) / 1e6:.2f} MB per model)"
                  + ("" if info["complete"] else "; the build is INCOMPLETE"),
                  f"- images {show(info['resolution'])} x {show(info['resolution'])}; input views per model: "
                  f"{show(info['views'])}; Mitsuba samples per pixel: {show(info['spp'])}; stored surface "
                  f"points: {show(info['points'])}; ground-truth sub-pixel buffer U: {show(info['U'])}",
                  f"- failed models: {info['failures']}", ""]
        splits = [s for s in ("train", "val", "test") if any(s in c for c in info["counts"].values())]
        splits += sorted({s for c in info["counts"].values() for s in c} - set(splits))
        order = sorted(info["counts"], key=lambda c: ({"seen": 0, "unseen": 1}.get(info["group"][c], 2), c))
        rows = [[c, info["group"][c] or "–"] + [str(info["counts"][c].get(s, 0)) for s in splits] for c in order]
        rows.append(["**total**", ""] + [str(sum(info["counts"][c].get(s, 0) for c in order)) for s in splits])
        lines += markdown_table(["category", "group"] + splits, rows)
        # example renders: the first model of the first few categories (seen first)
        shown = 0
        for c in order:
            if shown >= n_examples:
                break
            key = sorted(info["keys"][c])[0]
            try:
                k, row, _ = read_sample(folder, key)
                png = _save_png(sample_preview(row, tile=64), out / f"report_{d}_{shown}.png")
            except Exception as e:
                lines += [_na(f"example render of {key}", f"{type(e).__name__}: {e}"), ""]
                continue
            first = ("the photograph as the nets see it, its mask and the object coordinates aligned to it "
                     "from Pix3D's pose" if "photo_box" in row else "input renders, their object coordinates")
            lines += [f"![{k}]({png.name})", "",
                      f"*{k} ({c}): {first} (x, y, z as red, green, blue), "
                      "the ground-truth depth (near is yellow) and texture of the 8 fixed views.*", ""]
            shown += 1
    return lines


def _section_training(out: Path) -> list[str]:
    lines = ["## 2. Training", ""]
    root = out / "runs"
    if not root.is_dir():
        return lines + [_na("training runs", f"{root} not found"), ""]
    names = [n for n in RUN_NAMES if (root / n).is_dir()]
    names += sorted(p.name for p in root.iterdir() if p.is_dir() and p.name not in names)
    runs = []
    rows = []
    for n in names:
        cfg, _ = _read_json(root / n / "config.json")
        cfg = cfg if isinstance(cfg, dict) else {}
        c = cfg.get("config") or {}
        loss_path = root / n / "loss.csv"
        if not loss_path.is_file():
            rows.append([n, str(cfg.get("kind", "?")), "no loss.csv", "", "", "", "", ""])
            continue
        try:
            loss = read_loss_csv(loss_path)
        except (OSError, csv.Error) as e:
            rows.append([n, str(cfg.get("kind", "?")), f"unreadable loss.csv ({e})", "", "", "", "", ""])
            continue
        ep = loss["epoch"]
        last = ep[-1] if ep else (loss["step"][-1] if loss["step"] else {})
        done = "finished" if (root / n / "model.ckpt").is_file() else "not finished"
        planned = c.get("epochs")
        rows.append([n, str(cfg.get("kind", "?")),
                     f"{c.get('preset', '?')}, views {c.get('views', '?')}, batch {c.get('batch_size', '?')}, "
                     f"lr {c.get('lr', '?')}",
                     f"{len(ep)}" + (f" / {planned}" if planned else "") + f" ({done})",
                     str(int(last["step"])) if last.get("step") is not None else "–",
                     _f(last.get("train_loss"), 4) if last else "–",
                     _f(last.get("test_loss"), 4) if last.get("test_loss") is not None else "–",
                     _duration(last.get("seconds"))])
        runs.append((n, loss))
    lines += markdown_table(["run", "kind", "settings", "epochs", "steps", "last train loss", "last test loss", "time"],
                    rows)
    if not runs:
        return lines + [_na("training curves", "no run has a loss.csv"), ""]
    png = _plot_losses(runs, out / "report_training.png")
    lines += [f"![training curves]({png.name})", "",
              "*Mean train loss and test loss per epoch (log scale). coord: the 2D-3D net, "
              "coord_good trained on every input view, coord_bad on one per model; mdcn / mtdcn: "
              "the completion nets on the stage-2 views.*", ""]
    return lines


def _plot_losses(runs, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(runs)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.4 * rows), squeeze=False)
    for ax, (name, loss) in zip(axes.flat, runs):
        scope = "epoch" if loss["epoch"] else "step"
        recs = loss[scope]
        x = [r["epoch"] if scope == "epoch" else r["step"] for r in recs]
        any_pos = False
        for col, label in (("train_loss", "train"), ("test_loss", "test")):
            pts = [(xi, r[col]) for xi, r in zip(x, recs) if r.get(col) is not None and math.isfinite(r[col])]
            if pts:
                ax.plot(*zip(*pts), marker="o" if len(pts) < 30 else None, ms=3, label=label)
                any_pos |= any(v > 0 for _, v in pts)
        if any_pos:
            ax.set_yscale("log")
        ax.set_title(name)
        ax.set_xlabel(scope)
        ax.set_ylabel("loss")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path


def _cd_tables(groups: dict, methods: list[str]) -> list[str]:
    cols = [m for m in TABLE_METHODS if m in methods]
    lines = []
    for g in ("seen", "unseen", "other"):
        grp = groups.get(g)
        if not grp:
            if g != "other":
                lines += [_na(f"the table of {GROUP_TITLES[g]}", "the evaluation has no such models"), ""]
            continue
        if not cols:
            lines += [_na(f"the table of {GROUP_TITLES[g]}",
                          f"the evaluation has none of the methods {', '.join(TABLE_METHODS)}"), ""]
            continue
        lines += [f"### {GROUP_TITLES[g].capitalize()}", ""]
        rows = []
        for c, figs in (grp.get("categories") or {}).items():
            n = next((figs[m].get("n") for m in cols if m in figs), None)
            rows.append([c, str(n if n is not None else "–")] + [_cd_cell(figs.get(m)) for m in cols])
        mean = grp.get("mean") or {}
        n = next((mean[m].get("n") for m in cols if m in mean), None)
        rows.append(["**mean**", str(n if n is not None else "–")] + [_cd_cell(mean.get(m)) for m in cols])
        lines += markdown_table(["category", "models"] + [f"Ours-{m}" for m in cols], rows)
    return lines


def _section_tables(out: Path, groups: dict, methods: list[str], files: list[Path]) -> list[str]:
    lines = ["## 3. Chamfer distance per category", ""]
    if not files:
        return lines + [_na("evaluation tables", f"no metrics.json in {', '.join(str(out / d) for d in EVAL_DIRS)}"),
                        ""]
    lines += ["Chamfer distance x 100: mean Euclidean nearest-neighbour distance from the prediction to "
              "the ground-truth points plus the same the other way (object frame, bounding-box diagonal 1); "
              "in brackets the same after ICP alignment. Rows: categories and their mean (each category "
              "weighs the same, as in the paper). S_dt: MTDCN depth and texture; S_d+t: MDCN depth with "
              "MTDCN texture; S_d: MDCN depth. Read from " + ", ".join(f"`{p.relative_to(out)}`" for p in files)
              + ".", ""]
    return lines + _cd_tables(groups, methods)


def _mean_cd(groups, g, m):
    return ((groups.get(g) or {}).get("mean") or {}).get(m, {}).get("cd") if groups.get(g) else None


def _section_ablation(groups: dict, methods: list[str]) -> list[str]:
    lines = ["## 4. Partial shape P_d against the completed shape S_d+t", ""]
    if "P_d" not in methods or "S_d+t" not in methods:
        missing = [m for m in ("P_d", "S_d+t") if m not in methods]
        return lines + [_na("the ablation", f"the evaluation has no {', '.join(missing)}"), ""]
    gs = [g for g in ("seen", "unseen") if g in groups]
    lines += ["Mean CD x 100 (over categories, without ICP) of the partial shape P_d (the 2D-3D net's "
              "object coordinates of the input view) and of the completed shape S_d+t; the ratio says "
              "how much the view completion improves on the partial shape.", ""]
    rows = [["P_d"] + [_f(_mean_cd(groups, g, "P_d")) for g in gs],
            ["Ours-S_d+t"] + [_f(_mean_cd(groups, g, "S_d+t")) for g in gs],
            ["ratio P_d / S_d+t"] + [_f(_ratio(_mean_cd(groups, g, "P_d"), _mean_cd(groups, g, "S_d+t")))
                                     for g in gs]]
    lines += markdown_table([""] + [f"{g} (mean)" for g in gs], rows)
    rows, counts = [], []
    for g in gs:
        ratios = {}
        for c, figs in (groups[g].get("categories") or {}).items():
            p, s = (figs.get("P_d") or {}).get("cd"), (figs.get("S_d+t") or {}).get("cd")
            ratios[c] = _ratio(p, s)
            rows.append([c, g, _f(p), _f(s), _f(ratios[c])])
        known = {c: r for c, r in ratios.items() if r is not None}
        if known:
            halved = [c for c, r in known.items() if r >= 2]
            low = min(known, key=known.get)
            counts.append(f"- {g}: {len(halved)} of {len(ratios)} categories at 2x or more"
                          + (f" ({', '.join(halved)})" if halved else "")
                          + f"; the smallest ratio {_f(known[low])} ({low})")
    lines += ["Per category:", ""] + markdown_table(["category", "group", "P_d", "Ours-S_d+t", "ratio"], rows)
    return lines + counts + ([""] if counts else [])


def _section_oracle(out: Path, groups: dict) -> list[str]:
    lines = ["## 5. Oracle ceiling", ""]
    og, omethods, files = load_evaluations(out, ORACLE_DIRS)
    if not files:
        return lines + [_na("the oracle", f"no metrics.json in {out / ORACLE_DIRS[0]}"), ""]
    lines += ["`oracle`: the fusion of the ground-truth depth and texture of the 8 fixed views with the "
              "method's filters, i.e. what perfect completion nets would reach; `P_d_gt`: the partial "
              "shape from the ground-truth object coordinates of the input view. CD x 100 "
              "(after ICP in brackets); ours (S_d+t) beside it where evaluated.", ""]
    cols = [m for m in ("oracle", "P_d_gt") if m in omethods]
    rows = []
    for g in ("seen", "unseen", "other"):
        grp = og.get(g)
        if not grp:
            continue
        ours = groups.get(g) or {}
        items = list((grp.get("categories") or {}).items()) + [("**mean**", grp.get("mean") or {})]
        for c, figs in items:
            mine = (ours.get("mean") if c == "**mean**" else (ours.get("categories") or {}).get(c)) or {}
            row = [c, g] + [_cd_cell(figs.get(m)) for m in cols]
            if mine.get("S_d+t"):
                ceiling = (figs.get("oracle") or {}).get("cd")
                row += [_cd_cell(mine["S_d+t"]), _f(_ratio(mine["S_d+t"].get("cd"), ceiling))]
            else:
                row += ["–", "–"]
            rows.append(row)
    lines += markdown_table(["category", "group"] + cols + ["Ours-S_d+t", "S_d+t / oracle"], rows)
    for f in files:
        js, _ = _read_json(f)
        abl = (js or {}).get("filter_ablation")
        if abl:
            lines += _ablation_table(abl, f.relative_to(out))
    return lines


def _ablation_table(abl: dict, where) -> list[str]:
    """The fusion-filter ablation of an oracle run (``filter_ablation`` of its metrics.json)."""
    gs = [g for g in ("seen", "unseen", "other") if any(g in v for v in abl.values())]
    head = ["filters", "fused points"] + [f"CD {g}" for g in gs]
    rows = []
    for name, per in abl.items():
        pts = [per[g].get("n_pred") for g in gs if g in per and per[g].get("n_pred") is not None]
        rows.append([name, _f(np.mean(pts), 0) if pts else "–"] + [_cd_cell(per.get(g)) if g in per else "–"
                                                                   for g in gs])
    return ([f"Fusion filters on the ground-truth views (`{where}`): what each filter does to the oracle "
             "cloud (mean points per model; CD x 100, after ICP in brackets).", ""] + markdown_table(head, rows))


def _section_gap(out: Path) -> list[str]:
    lines = ["## 6. Stage-2 gap (the good / bad 2D-3D net scheme)", ""]
    m, why = _read_yaml(out / "stage2" / "manifest.yaml")
    if not isinstance(m, dict):
        return lines + [_na("the stage-2 gap", why or "the stage-2 manifest is empty"), ""]
    gap = m.get("gap") or {}
    figs = gap.get("figures") or {}
    if not figs:
        return lines + [_na("the stage-2 gap", "the stage-2 manifest has no gap figures"), ""]
    lines += ["The completion nets train on partial views that the bad net B makes from training images and "
              "are tested on partial views that the good net G makes from test images. Figures of the partial "
              "views: depth_mae, mean |partial depth - ground truth| on pixels filled in both (object units); "
              "coverage, the fraction of ground-truth pixels filled; spurious, the fraction of partial pixels "
              "where the ground truth is empty; coord_l1, the 2D-3D net's mean absolute coordinate error. "
              "train_good is measured only (not written).", ""]
    keys = ("depth_mae", "coverage", "spurious", "coord_l1")
    rows = [[name, str(f.get("rows", "–"))] + [_f(f.get(k), 4) for k in keys] for name, f in figs.items()]
    for name in ("with_scheme", "without_scheme"):
        d = gap.get(name)
        if isinstance(d, dict):
            rows.append([f"*{name}*", ""] + [_f(d.get(k), 4) for k in keys])
    lines += markdown_table(["partial views", "rows"] + list(keys), rows)
    defs = gap.get("definition") or {}
    if defs.get("with_scheme"):
        lines += [f"with_scheme = {defs['with_scheme']}; without_scheme = {defs.get('without_scheme', '?')}. "
                  "The scheme works when the with_scheme differences are nearer zero.", ""]
    # the paper's relative difference eps = |f(X2) - f(T2)| / f(X2)
    test = next((figs[k] for k in ("test_good", "val_good") if k in figs), None)
    if test:
        rows = []
        for k in ("coord_l1", "depth_mae"):
            cells = [k]
            for train_name in ("train_bad", "train_good"):
                tr = (figs.get(train_name) or {}).get(k)
                r = _ratio(abs(float(tr) - float(test[k])), tr) if tr is not None and test.get(k) is not None \
                    else None
                cells.append(_f(r, 3) if train_name in figs else "–")
            rows.append(cells)
        lines += ["The paper's relative difference eps = |f(X2) - f(T2)| / f(X2) between the completion nets' "
                  "training inputs X2 and test inputs T2 (smaller is better):", ""]
        lines += markdown_table(["figure f", "eps with the scheme (X2 from B)", "eps without (X2 from G)"], rows)
    rc = m.get("rows") or {}
    if rc:
        lines += ["Stage-2 rows: " + ", ".join(f"{k} {v}" for k, v in rc.items()) + ".", ""]
    return lines


def _example_picture(z: dict) -> tuple[object, list[str], dict]:
    """(PIL image, notes, info) of one example (:func:`pipelines.examples.read_example`); an empty
    array is a part the method did not make (no such net, or an empty cloud)."""
    from common.pictures import colorize_coord, colorize_depth, grid, white_background
    from recon.inference.reconstructor import render_views

    notes = []
    rgb, mask, coord, part, mdcn, tex, cloud, gt = (
        z[k] if z[k].size else None
        for k in ("rgb", "mask", "coord_pred", "part_depth", "mdcn_depth", "mtdcn_texture", "cloud", "gt_points"))
    rows = []
    first = []
    if rgb is not None:
        m = mask.astype(bool) if mask is not None else np.ones(rgb.shape[:2], bool)
        first.append(white_background(np.asarray(rgb, np.uint8), m))
    if coord is not None:
        cm = mask.astype(bool) if mask is not None else None
        first.append(colorize_coord(np.asarray(coord, np.float32), cm))
    if first:
        rows.append(("input, coords", first))
    else:
        notes.append("no input image or coordinates in the file")
    views = [v for v in EXAMPLE_VIEWS]
    if part is not None:
        views = [v for v in views if v < len(part)]
        pd = np.asarray(part, np.float32)
        rows.append(("partial depth", [colorize_depth(pd[v]) for v in views]))
    if mdcn is not None:
        md = np.asarray(mdcn, np.float32)
        views = [v for v in views if v < len(md)]
        valid = md[md > 0]
        lo, hi = (float(valid.min()), float(valid.max())) if valid.size else (None, None)
        rows.append(("MDCN depth", [colorize_depth(md[v], lo, hi) for v in views]))
    if tex is not None:
        t = np.asarray(tex, np.uint8)
        views = [v for v in views if v < len(t)]
        rows.append(("MTDCN texture", [white_background(t[v], mdcn[v] > 0) if mdcn is not None else t[v]
                                       for v in views]))
    E = render_views()  # the two viewpoints the clouds are shown from
    pics = []
    info = {}
    if cloud is not None:
        cloud = np.asarray(cloud, np.float32)
        info["cloud"] = len(cloud)
        pics += [_cloud_picture(cloud, E[i]) for i in range(len(E))]
    else:
        notes.append("no fused cloud in the file")
    if gt is not None:
        gt = np.asarray(gt, np.float32)
        info["gt"] = len(gt)
        pics += [_cloud_picture(gt, E[i]) for i in range(len(E))]
    else:
        notes.append("no ground-truth points in the file")
    if pics:
        rows.append(("S_d+t | GT", pics))
    if not rows:
        return None, notes, info
    return grid(rows, tile=TILE), notes, info


def _section_examples(out: Path, n_examples: int) -> list[str]:
    lines = ["## 7. Example reconstructions", ""]
    folder = out / "predict"
    files = sorted(folder.glob("example_*.npz"),
                   key=lambda p: (int(re.sub(r"\D", "", p.stem) or 0), p.name)) if folder.is_dir() else []
    if not files:
        return lines + [_na("example reconstructions", f"no example_*.npz in {folder}"), ""]
    records = _records_by_key(out)
    lines += [f"Rows: the input image and the predicted object coordinates; the partial depth (joint "
              f"projection of the predicted partial cloud), the depth completed by MDCN and the texture "
              f"completed by MTDCN in fixed views {', '.join(str(v + 1) for v in EXAMPLE_VIEWS)} of 8; "
              "the fused coloured cloud S_d+t from two viewpoints, then the ground-truth points from the "
              "same two viewpoints.", ""]
    for i, p in enumerate(files[:n_examples]):
        try:
            z = read_example(p)
            img, notes, info = _example_picture(z)
        except Exception as e:
            lines += [_na(f"example {p.name}", f"{type(e).__name__}: {e}"), ""]
            continue
        key, cat = z["key"], z["category"]
        if img is None:
            lines += [_na(f"example {p.name}", "; ".join(notes)), ""]
            continue
        png = _save_png(img, out / f"report_example_{i}.png")
        cap = f"{key} ({cat})"
        if "cloud" in info:
            cap += f": {info['cloud']} fused points"
        if "gt" in info:
            cap += f", {info['gt']} ground-truth points"
        rec = records.get((key, "S_d+t"))
        if rec and rec.get("cd") not in (None, ""):
            cap += f"; CD x 100 of S_d+t {_f(rec['cd'])}"
            if rec.get("cd_icp") not in (None, ""):
                cap += f" ({_f(rec['cd_icp'])} after ICP)"
        lines += [f"![{key}]({png.name})", "", f"*{cap}.*" + (" " + "; ".join(notes) + "." if notes else ""), ""]
    return lines


def _section_timings(out: Path, state) -> list[str]:
    lines = ["## 8. Time and memory per step", ""]
    if state is None:
        state, why = _read_json(out / "state.json")
        if not isinstance(state, dict):
            return lines + [_na("timings", why or "state.json is empty"), ""]
    steps = state.get("steps") or {}
    if not steps:
        return lines + [_na("timings", "no steps recorded"), ""]
    rows = []
    total = 0.0
    peak = None
    for name, rec in steps.items():
        rec = rec if isinstance(rec, dict) else {}
        s = rec.get("seconds")
        if isinstance(s, (int, float)) and math.isfinite(s):
            total += float(s)
        mb = rec.get("peak_rss_mb")
        if isinstance(mb, (int, float)) and math.isfinite(mb):
            peak = mb if peak is None else max(peak, mb)
        rows.append([name, str(rec.get("status", "?")), _duration(s),
                     _f(mb, 0) if mb is not None else "–"])
    rows.append(["**total**", "", _duration(total), _f(peak, 0) if peak is not None else "–"])
    lines += ["Wall time of each step and the peak resident memory of the pipeline process (and its finished "
              "children) at the step's end, MB.", ""]
    lines += markdown_table(["step", "status", "time", "peak RSS MB"], rows)
    failed = [n for n, r in steps.items() if isinstance(r, dict) and r.get("status") not in ("done", None)]
    for n in failed:
        err = steps[n].get("error")
        lines += [f"- step `{n}`: {steps[n].get('status')}" + (f" ({err})" if err else "")]
    if failed:
        lines.append("")
    return lines


# ----------------------------------------------------------------------------
# entry points


def write_report(out, *, title: str | None = None, state: dict | None = None, extra: list[str] | None = None,
                 n_examples: int = 3, n_data_examples: int = 2) -> Path:
    """Write ``out/report.md`` and the pictures beside it (``out/report_*.png``); return the md path.

    Args:
        out: a pipeline output folder (layout in the module docstring).
        title: first heading (default: "Report: <folder name>").
        state: the step record to show (``{"steps": {name: {status, seconds, peak_rss_mb}}}``);
            default: ``out/state.json``.
        extra: markdown lines appended as a last section (e.g. the paper's figures beside ours).
        n_examples: prediction examples to draw. n_data_examples: dataset samples to draw.
    """
    from common.files import check_folder

    out = check_folder(out, what="pipeline folder")
    for old in out.glob("report_*.png"):
        old.unlink()
    groups, methods, files = load_evaluations(out)
    lines = [f"# {title or 'Report: ' + out.resolve().name}", "",
             f"Pipeline output folder `{out.resolve()}`. Every figure below is read from the files in it.", ""]
    sections = [
        lambda: _section_dataset(out, n_data_examples),
        lambda: _section_training(out),
        lambda: _section_tables(out, groups, methods, files),
        lambda: _section_ablation(groups, methods) if files else
        ["## 4. Partial shape P_d against the completed shape S_d+t", "",
         _na("the ablation", "no evaluation"), ""],
        lambda: _section_oracle(out, groups),
        lambda: _section_gap(out),
        lambda: _section_examples(out, n_examples),
        lambda: _section_timings(out, state),
    ]
    for make in sections:
        try:
            lines += make()
        except Exception as e:  # one broken artefact must not cost the whole report
            log.exception("report section failed")
            lines += [_na("a section", f"{type(e).__name__}: {e}"), ""]
    if extra:
        lines += list(extra) + [""]
    text = "\n".join(lines)
    if NON_FINITE in text:
        text += "\n" + NON_FINITE_NOTE + "\n"
    path = out / "report.md"
    atomic_write(path, text)
    return path


_IMG = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")
_BAD_NUMBER = re.compile(r"(?<![A-Za-z])(nan|[+-]?inf(inity)?)(?![A-Za-z])", re.IGNORECASE)


def _json_problems(path: Path) -> list[str]:
    problems = []

    def bad_constant(name):
        problems.append(f"{path}: non-finite number {name}")
        return float("nan")

    try:
        obj = json.loads(path.read_text(), parse_constant=bad_constant)
    except (OSError, ValueError) as e:
        return [f"{path}: unreadable JSON ({e})"]
    for g, grp in ((obj.get("groups") or {}) if isinstance(obj, dict) else {}).items():
        for m, fig in ((grp or {}).get("mean") or {}).items():
            if isinstance(fig, dict) and fig.get("cd", 0) is None:
                problems.append(f"{path}: no finite mean CD for method {m} in group {g}")
    return problems


def check_report(out) -> list[str]:
    """Problems of the report in ``out``: missing or unreadable pictures it references,
    non-finite numbers in its tables or in the JSON artefacts it reads. Empty when all is well."""
    from PIL import Image

    out = Path(out)
    md = out / "report.md"
    if not md.is_file():
        return [f"{md} does not exist"]
    text = md.read_text()
    problems = []
    for ref in _IMG.findall(text):
        p = out / ref
        if not p.is_file():
            problems.append(f"picture {ref} is referenced but missing")
            continue
        try:
            with Image.open(p) as im:
                im.verify()
        except Exception as e:
            problems.append(f"picture {ref} is unreadable: {e}")
    for i, line in enumerate(text.splitlines(), 1):
        if not line.startswith("|"):
            continue
        if _BAD_NUMBER.search(line):
            problems.append(f"report.md line {i}: non-finite number in a table: {line}")
        if NON_FINITE in line:
            problems.append(f"report.md line {i}: a table cell has no finite value: {line}")
    for d in EVAL_DIRS + ORACLE_DIRS:
        p = out / d / "metrics.json"
        if p.is_file():
            problems += _json_problems(p)
    if (out / "state.json").is_file():
        problems += [q for q in _json_problems(out / "state.json") if "non-finite" in q or "unreadable" in q]
    return problems


def main(argv=None) -> int:
    """``python -m pipelines.report OUT``: (re)write OUT/report.md and list its problems."""
    from common.errors import run_command

    return run_command(_main, argv)


def _main(argv) -> int:
    from common.errors import ArgumentParser

    p = ArgumentParser(prog="python -m pipelines.report", description=write_report.__doc__.split("\n")[0])
    p.add_argument("out", help="pipeline output folder")
    args = p.parse_args(argv)
    path = write_report(args.out)
    print(f"report: {path}")
    problems = check_report(args.out)
    for q in problems:
        print(f"  problem: {q}")
    return 1 if problems else 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
