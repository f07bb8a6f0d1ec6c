"""The sections of ``report.md``, each from the artefacts of a pipeline folder: the dataset, training,
the Chamfer tables, the P_d against S_d+t ablation, the oracle ceiling, the stage-2 gap, the examples
and the timings. Each returns its markdown lines; a missing artefact gives a "Not available" line."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from common.format import duration
from common.tables import markdown_table
from recon.evaluation.means import mean_label

from ..examples import read_example
from .artefacts import (DATA_DIRS, EVAL_DIRS, ORACLE_DIRS, RUN_NAMES, dataset_summary, load_evaluations, read_json,
                        read_folder_manifest, read_loss_csv, records_by_key)
from .cells import cd_cell, not_available, number, ratio
from .figures import EXAMPLE_VIEWS, example_picture, plot_losses, save_png

#: columns of the per-category tables (the paper's)
TABLE_METHODS = ("S_dt", "S_d+t", "S_d")
GROUP_TITLES = {"seen": "seen categories", "unseen": "unseen categories", "other": "other categories"}


def section_dataset(out: Path, n_examples: int) -> list[str]:
    from datagen.inspection import read_sample, sample_preview

    lines = ["## 1. Dataset", ""]
    for d in DATA_DIRS:
        folder = out / d
        if not (folder / "manifest.yaml").is_file():
            if d == DATA_DIRS[0]:
                lines += [not_available("the dataset", f"{folder}/manifest.yaml not found"), ""]
            continue
        try:
            info = dataset_summary(folder)
        except Exception as e:
            lines += [not_available(f"the dataset in `{d}/`", f"cannot read it: {type(e).__name__}: {e}"), ""]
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
                png = save_png(sample_preview(row, tile=64), out / f"report_{d}_{shown}.png")
            except Exception as e:
                lines += [not_available(f"example render of {key}", f"{type(e).__name__}: {e}"), ""]
                continue
            first = ("the photograph as the nets see it, its mask and the object coordinates aligned to it "
                     "from Pix3D's pose" if "photo_box" in row else "input renders, their object coordinates")
            lines += [f"![{k}]({png.name})", "",
                      f"*{k} ({c}): {first} (x, y, z as red, green, blue), "
                      "the ground-truth depth (near is yellow) and texture of the 8 fixed views.*", ""]
            shown += 1
    return lines


def section_training(out: Path) -> list[str]:
    lines = ["## 2. Training", ""]
    root = out / "runs"
    if not root.is_dir():
        return lines + [not_available("training runs", f"{root} not found"), ""]
    names = [n for n in RUN_NAMES if (root / n).is_dir()]
    names += sorted(p.name for p in root.iterdir() if p.is_dir() and p.name not in names)
    runs = []
    rows = []
    for n in names:
        cfg, _ = read_json(root / n / "config.json")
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
                     number(last.get("train_loss"), 4) if last else "–",
                     number(last.get("test_loss"), 4) if last.get("test_loss") is not None else "–",
                     duration(last.get("seconds"), missing="–")])
        runs.append((n, loss))
    lines += markdown_table(["run", "kind", "settings", "epochs", "steps", "last train loss", "last test loss", "time"],
                    rows)
    if not runs:
        return lines + [not_available("training curves", "no run has a loss.csv"), ""]
    png = plot_losses(runs, out / "report_training.png")
    lines += [f"![training curves]({png.name})", "",
              "*Mean train loss and test loss per epoch (log scale). coord: the 2D-3D net, "
              "coord_good trained on every input view, coord_bad on one per model; mdcn / mtdcn: "
              "the completion nets on the stage-2 views.*", ""]
    return lines



def _mean_rows(grp: dict) -> list[tuple[str, dict]]:
    """A group's mean rows: the paper's kind in bold (``**mean over models**``, ...), the other below."""
    kind = grp.get("mean_kind")
    rows = [(f"**{mean_label(kind)}**", grp.get("mean") or {})]
    return rows + [(mean_label(k), figs or {}) for k, figs in (grp.get("means") or {}).items() if k != kind]


def _cd_tables(groups: dict, methods: list[str]) -> list[str]:
    cols = [m for m in TABLE_METHODS if m in methods]
    lines = []
    for g in ("seen", "unseen", "other"):
        grp = groups.get(g)
        if not grp:
            if g != "other":
                lines += [not_available(f"the table of {GROUP_TITLES[g]}", "the evaluation has no such models"), ""]
            continue
        if not cols:
            lines += [not_available(f"the table of {GROUP_TITLES[g]}",
                          f"the evaluation has none of the methods {', '.join(TABLE_METHODS)}"), ""]
            continue
        lines += [f"### {GROUP_TITLES[g].capitalize()}", ""]
        rows = []
        for c, figs in (grp.get("categories") or {}).items():
            n = next((figs[m].get("n") for m in cols if m in figs), None)
            rows.append([c, str(n if n is not None else "–")] + [cd_cell(figs.get(m)) for m in cols])
        for name, mean in _mean_rows(grp):
            n = next((mean[m].get("n") for m in cols if m in mean), None)
            rows.append([name, str(n if n is not None else "–")] + [cd_cell(mean.get(m)) for m in cols])
        lines += markdown_table(["category", "models"] + [f"Ours-{m}" for m in cols], rows)
    return lines


def section_tables(out: Path, groups: dict, methods: list[str], files: list[Path]) -> list[str]:
    lines = ["## 3. Chamfer distance per category", ""]
    if not files:
        where = ", ".join(str(out / d) for d in EVAL_DIRS)
        return lines + [not_available("evaluation tables", f"no metrics.json in {where}"), ""]
    lines += ["Chamfer distance x 100: mean Euclidean nearest-neighbour distance from the prediction to "
              "the ground-truth points plus the same the other way (object frame, bounding-box diagonal 1); "
              "in brackets the same after ICP alignment. Rows: categories, then the mean the paper prints in "
              "bold (over models for seen categories, over categories for unseen ones, over images on "
              "Pix3D) and the other mean below it (where every category has as many models, both are the "
              "same). S_dt: MTDCN depth and texture; S_d+t: MDCN depth with "
              "MTDCN texture; S_d: MDCN depth. Read from " + ", ".join(f"`{p.relative_to(out)}`" for p in files)
              + ".", ""]
    return lines + _cd_tables(groups, methods)


def _mean_cd(groups, g, m):
    return ((groups.get(g) or {}).get("mean") or {}).get(m, {}).get("cd") if groups.get(g) else None


def section_ablation(groups: dict, methods: list[str]) -> list[str]:
    lines = ["## 4. Partial shape P_d against the completed shape S_d+t", ""]
    if "P_d" not in methods or "S_d+t" not in methods:
        missing = [m for m in ("P_d", "S_d+t") if m not in methods]
        return lines + [not_available("the ablation", f"the evaluation has no {', '.join(missing)}"), ""]
    gs = [g for g in ("seen", "unseen") if g in groups]
    lines += ["Mean CD x 100 (the tables' bold mean, without ICP) of the partial shape P_d (the 2D-3D net's "
              "object coordinates of the input view) and of the completed shape S_d+t; the ratio says "
              "how much the view completion improves on the partial shape.", ""]
    rows = [["P_d"] + [number(_mean_cd(groups, g, "P_d")) for g in gs],
            ["Ours-S_d+t"] + [number(_mean_cd(groups, g, "S_d+t")) for g in gs],
            ["ratio P_d / S_d+t"] + [number(ratio(_mean_cd(groups, g, "P_d"), _mean_cd(groups, g, "S_d+t")))
                                     for g in gs]]
    lines += markdown_table([""] + [f"{g} ({mean_label(groups[g].get('mean_kind'))})" for g in gs], rows)
    rows, counts = [], []
    for g in gs:
        ratios = {}
        for c, figs in (groups[g].get("categories") or {}).items():
            p, s = (figs.get("P_d") or {}).get("cd"), (figs.get("S_d+t") or {}).get("cd")
            ratios[c] = ratio(p, s)
            rows.append([c, g, number(p), number(s), number(ratios[c])])
        known = {c: r for c, r in ratios.items() if r is not None}
        if known:
            halved = [c for c, r in known.items() if r >= 2]
            low = min(known, key=known.get)
            counts.append(f"- {g}: {len(halved)} of {len(ratios)} categories at 2x or more"
                          + (f" ({', '.join(halved)})" if halved else "")
                          + f"; the smallest ratio {number(known[low])} ({low})")
    lines += ["Per category:", ""] + markdown_table(["category", "group", "P_d", "Ours-S_d+t", "ratio"], rows)
    return lines + counts + ([""] if counts else [])


def section_oracle(out: Path, groups: dict) -> list[str]:
    lines = ["## 5. Oracle ceiling", ""]
    og, omethods, files = load_evaluations(out, ORACLE_DIRS)
    if not files:
        return lines + [not_available("the oracle", f"no metrics.json in {out / ORACLE_DIRS[0]}"), ""]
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
        label = f"**{mean_label(grp.get('mean_kind'))}**"
        items = list((grp.get("categories") or {}).items()) + [(label, grp.get("mean") or {})]
        for c, figs in items:
            mine = (ours.get("mean") if c == label else (ours.get("categories") or {}).get(c)) or {}
            row = [c, g] + [cd_cell(figs.get(m)) for m in cols]
            if mine.get("S_d+t"):
                ceiling = (figs.get("oracle") or {}).get("cd")
                row += [cd_cell(mine["S_d+t"]), number(ratio(mine["S_d+t"].get("cd"), ceiling))]
            else:
                row += ["–", "–"]
            rows.append(row)
    lines += markdown_table(["category", "group"] + cols + ["Ours-S_d+t", "S_d+t / oracle"], rows)
    for f in files:
        js, _ = read_json(f)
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
        rows.append([name, number(np.mean(pts), 0) if pts else "–"] + [cd_cell(per.get(g)) if g in per else "–"
                                                                   for g in gs])
    return ([f"Fusion filters on the ground-truth views (`{where}`): what each filter does to the oracle "
             "cloud (mean points per model; CD x 100, after ICP in brackets).", ""] + markdown_table(head, rows))


def section_gap(out: Path) -> list[str]:
    lines = ["## 6. Stage-2 gap (the good / bad 2D-3D net scheme)", ""]
    m, why = read_folder_manifest(out / "stage2")
    if m is None:
        return lines + [not_available("the stage-2 gap", why), ""]
    gap = m.get("gap") or {}
    figs = gap.get("figures") or {}
    if not figs:
        return lines + [not_available("the stage-2 gap", "the stage-2 manifest has no gap figures"), ""]
    lines += ["The completion nets train on partial views that the bad net B makes from training images and "
              "are tested on partial views that the good net G makes from test images. Figures of the partial "
              "views: depth_mae, mean |partial depth - ground truth| on pixels filled in both (object units); "
              "coverage, the fraction of ground-truth pixels filled; spurious, the fraction of partial pixels "
              "where the ground truth is empty; coord_l1, the 2D-3D net's mean absolute coordinate error. "
              "train_good is measured only (not written).", ""]
    keys = ("depth_mae", "coverage", "spurious", "coord_l1")
    rows = [[name, str(f.get("rows", "–"))] + [number(f.get(k), 4) for k in keys] for name, f in figs.items()]
    for name in ("with_scheme", "without_scheme"):
        d = gap.get(name)
        if isinstance(d, dict):
            rows.append([f"*{name}*", ""] + [number(d.get(k), 4) for k in keys])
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
                r = ratio(abs(float(tr) - float(test[k])), tr) if tr is not None and test.get(k) is not None \
                    else None
                cells.append(number(r, 3) if train_name in figs else "–")
            rows.append(cells)
        lines += ["The paper's relative difference eps = |f(X2) - f(T2)| / f(X2) between the completion nets' "
                  "training inputs X2 and test inputs T2 (smaller is better):", ""]
        lines += markdown_table(["figure f", "eps with the scheme (X2 from B)", "eps without (X2 from G)"], rows)
    rc = m.get("rows") or {}
    if rc:
        lines += ["Stage-2 rows: " + ", ".join(f"{k} {v}" for k, v in rc.items()) + ".", ""]
    return lines

def section_examples(out: Path, n_examples: int) -> list[str]:
    lines = ["## 7. Example reconstructions", ""]
    folder = out / "predict"
    files = sorted(folder.glob("example_*.npz"),
                   key=lambda p: (int(re.sub(r"\D", "", p.stem) or 0), p.name)) if folder.is_dir() else []
    if not files:
        return lines + [not_available("example reconstructions", f"no example_*.npz in {folder}"), ""]
    records = records_by_key(out)
    lines += [f"Rows: the input image and the predicted object coordinates; the partial depth (joint "
              f"projection of the predicted partial cloud), the depth completed by MDCN and the texture "
              f"completed by MTDCN in fixed views {', '.join(str(v + 1) for v in EXAMPLE_VIEWS)} of 8; "
              "the fused coloured cloud S_d+t from two viewpoints, then the ground-truth points from the "
              "same two viewpoints.", ""]
    for i, p in enumerate(files[:n_examples]):
        try:
            z = read_example(p)
            img, notes, info = example_picture(z)
        except Exception as e:
            lines += [not_available(f"example {p.name}", f"{type(e).__name__}: {e}"), ""]
            continue
        key, cat = z["key"], z["category"]
        if img is None:
            lines += [not_available(f"example {p.name}", "; ".join(notes)), ""]
            continue
        png = save_png(img, out / f"report_example_{i}.png")
        cap = f"{key} ({cat})"
        if "cloud" in info:
            cap += f": {info['cloud']} fused points"
        if "gt" in info:
            cap += f", {info['gt']} ground-truth points"
        rec = records.get((key, "S_d+t"))
        if rec and rec.get("cd") not in (None, ""):
            cap += f"; CD x 100 of S_d+t {number(rec['cd'])}"
            if rec.get("cd_icp") not in (None, ""):
                cap += f" ({number(rec['cd_icp'])} after ICP)"
        lines += [f"![{key}]({png.name})", "", f"*{cap}.*" + (" " + "; ".join(notes) + "." if notes else ""), ""]
    return lines


def section_timings(out: Path, state) -> list[str]:
    lines = ["## 8. Time and memory per step", ""]
    if state is None:
        state, why = read_json(out / "state.json")
        if not isinstance(state, dict):
            return lines + [not_available("timings", why or "state.json is empty"), ""]
    steps = state.get("steps") or {}
    if not steps:
        return lines + [not_available("timings", "no steps recorded"), ""]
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
        rows.append([name, str(rec.get("status", "?")), duration(s, missing="–"),
                     number(mb, 0) if mb is not None else "–"])
    rows.append(["**total**", "", duration(total, missing="–"), number(peak, 0) if peak is not None else "–"])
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
