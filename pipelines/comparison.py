"""Our figures beside the paper's published ones (``OUT/paper.md`` and the last section of each task's
report): :func:`comparison_markdown`, with the published tables of ``paper_numbers.yaml``
(:func:`paper_numbers`)."""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

from common.tables import markdown_table
from recon.evaluation.means import R2N2_TEST_COUNTS, mean_label, other_kind, table_mean

from .report import cd_cell, load_evaluations, number, ratio, read_json

PIX3D_NOTE = ("Pix3D: the input views are Pix3D's real photographs (truncated and occluded ones dropped), "
              "cropped to their masks with a margin, padded to a square and resized, background black; "
              "Chamfer distances against 1,024 points of each model (Table 3's protocol) and 40,000 "
              "(the supplementary's); the 2D-3D net's coordinate error is measured against object "
              "coordinates aligned to each photo from Pix3D's pose.")


@functools.cache
def paper_numbers() -> dict:
    """The paper's published tables of ``pipelines/paper_numbers.yaml``, by the label of each table
    in the paper's TeX (``tab:shapenet-seen``, ...); a cell is a tuple (CD, CD after ICP)."""
    import yaml

    def frozen(x):
        if isinstance(x, dict):
            return {k: frozen(v) for k, v in x.items()}
        return tuple(frozen(v) for v in x) if isinstance(x, list) else x

    return frozen(yaml.safe_load((resources.files(__package__) / "paper_numbers.yaml").read_text()))


def _paper_cell(c) -> str:
    cd, icp = c
    cd, icp = (None if x is None else round(x, 2) for x in (cd, icp))
    if cd is None and icp is None:
        return "–"
    if cd is None:
        return f"({icp:.2f})"
    return f"{cd:.2f}" if icp is None else f"{cd:.2f} ({icp:.2f})"


def _our_cell(fig) -> str:
    return cd_cell(fig) if fig else "–"


def _our_figs(groups: dict, group: str, cat: str, method: str):
    """Our figures of ``method`` in ``cat`` of ``group``: ``mean`` is the group's mean row (the
    paper's kind), ``mean:<kind>`` its mean of that kind."""
    g = groups.get(group) or {}
    if cat == "mean":
        figs = g.get("mean")
    elif cat.startswith("mean:"):
        figs = (g.get("means") or {}).get(cat[5:])
    else:
        figs = (g.get("categories") or {}).get(cat)
    return (figs or {}).get(method)


def _paper_other_mean(paper_rows: dict, i: int, kind: str, counts: dict | None):
    """The paper's mean of ``kind`` of column ``i``, from its per-category rows (None: not computable)."""
    if kind != "categories" and counts is None:
        return None, None
    cells = {c: v[i] for c, v in paper_rows.items() if c != "mean"}
    return tuple(table_mean({c: cell[k] for c, cell in cells.items()}, kind, counts) for k in (0, 1))


def _compare(paper_rows: dict, methods: tuple, keep: tuple, groups: dict, group: str,
             kind: str, counts: dict | None = None, extra_cats: bool = True) -> list[str]:
    """Rows: the paper's categories (+ ours not in the paper), then its mean row (of ``kind``, our
    mean of that kind beside it) and the other mean (the paper's computed from its rows by
    :func:`recon.evaluation.means.table_mean`, weights ``counts``); paper's columns in ``keep``, then ours."""
    idx = [methods.index(m) for m in keep]
    cats = [c for c in paper_rows if c != "mean"]
    if extra_cats:
        cats += sorted(set((groups.get(group) or {}).get("categories") or {}) - set(cats))
    other = other_kind(kind)
    rows = []
    for c in cats:
        paper = paper_rows.get(c)
        rows.append([c] + [_paper_cell(paper[i]) if paper else "–" for i in idx]
                    + [_our_cell(_our_figs(groups, group, c, m)) for m in ("S_dt", "S_d+t")])
    rows.append([f"**{mean_label(kind)}**"] + [_paper_cell(paper_rows["mean"][i]) for i in idx]
                + [_our_cell(_our_figs(groups, group, f"mean:{kind}", m)) for m in ("S_dt", "S_d+t")])
    rows.append([f"{mean_label(other)} (paper's computed from its rows)"]
                + [_paper_cell(_paper_other_mean(paper_rows, i, other, counts)) for i in idx]
                + [_our_cell(_our_figs(groups, group, f"mean:{other}", m)) for m in ("S_dt", "S_d+t")])
    head = ["category"] + [f"paper {methods[i]}" for i in idx] + ["ours S_dt", "ours S_d+t"]
    return markdown_table(head, rows)


#: the paper's columns shown beside ours in the per-category tables
SHOWN = ("3D-LMNet", "Ours-S_dt", "Ours-S_d+t")


def _task_a(out: Path, published: dict) -> list[str]:
    seen = load_evaluations(out / "A", ("eval",))[0]
    unseen = load_evaluations(out / "A", ("eval-unseen",))[0]
    table, untable = published["tab:shapenet-seen"], published["tab:shapenet-unseen"]
    return (["### Task A, seen categories (paper: Table tab:shapenet-seen)", "",
             "The paper's mean is over test models (each category weighted by the 3D-R2N2 test split's "
             "model count); ours too (by the same counts on ShapeNet's test split, else by the models "
             "evaluated).", ""]
            + _compare(table["rows"], table["methods"], SHOWN, seen, "seen", table["mean"], R2N2_TEST_COUNTS)
            + ["### Task A, unseen categories (paper: Table tab:shapenet-unseen)", "",
               "The paper's mean is over categories; ours too.", ""]
            + _compare(untable["rows"], untable["methods"], SHOWN, unseen, "unseen", untable["mean"]))


def _contribution_row(name: str, paper_cell, groups: dict, cat: str) -> list[str]:
    pd, sdt = paper_cell
    o_pd = (_our_figs(groups, "seen", cat, "P_d") or {}).get("cd")
    o_s = (_our_figs(groups, "seen", cat, "S_d+t") or {}).get("cd")
    return [name, f"{pd:.2f}", f"{sdt:.2f}", "–" if o_pd is None else number(o_pd),
            "–" if o_s is None else number(o_s), "–" if ratio(o_pd, o_s) is None else number(ratio(o_pd, o_s))]


def _contribution(out: Path, tasks, published: dict) -> list[str]:
    table = published["tab:contribution"]
    rows = []
    if "A" in tasks:
        seen = load_evaluations(out / "A", ("eval",))[0]
        rows += [_contribution_row(f"**{mean_label(table['mean'])}**" if c == "mean" else c, cell, seen,
                                   f"mean:{table['mean']}" if c == "mean" else c)
                 for c, cell in table["multi"].items()]
    if "B" in tasks:
        single = load_evaluations(out / "B", ("eval",))[0]
        rows.append(_contribution_row("chair (single-category task)", table["single"]["chair"], single, "mean"))
    return (["### P_d against S_d+t (paper: Table tab:contribution), CD without ICP", ""]
            + markdown_table(["category", "paper P_d", "paper S_d+t", "ours P_d", "ours S_d+t", "ours P_d / S_d+t"],
                             rows))


def _task_b(out: Path, published: dict) -> list[str]:
    single = load_evaluations(out / "B", ("eval",))[0]
    rows = [[m, f"{v:.2f}"] for m, v in published["tab:one-category"].items()]
    rows += [[f"**ours {m}**", _our_cell(_our_figs(single, "seen", "mean", m))] for m in ("S_dt", "S_d+t")]
    return (["### Task B, single category: chairs (paper: Table tab:one-category), CD without ICP", ""]
            + markdown_table(["method", "CD"], rows))


def _task_c(out: Path, published: dict) -> list[str]:
    pix = load_evaluations(out / "C", ("eval",))[0]
    js, _ = read_json(out / "C" / "eval" / "metrics.json")
    by_gt = (js or {}).get("groups_by_gt") or {} if isinstance(js, dict) else {}
    pix = by_gt.get("points_1024") or pix  # the paper's Table 3 counts 1,024 ground-truth points
    table = published["tab:pix3d-seen-unseen"]
    lines = ["### Task C, Pix3D (paper: Table tab:pix3d-seen-unseen, 1,024 GT points)", "", PIX3D_NOTE,
             "The paper's mean-seen and mean-unseen rows are means over images (each photograph weighs the "
             "same); ours too.", ""]
    for g in ("seen", "unseen"):
        lines += [f"{g.capitalize()} categories:", ""] + _compare(table[g], table["methods"], SHOWN, pix, g,
                                                                  table["mean"])
    return lines


def _icp_improvement(out: Path, published: dict) -> list[str]:
    groups = {"S-seen": (out / "A", "eval", "seen"), "S-unseen": (out / "A", "eval-unseen", "unseen"),
              "P-seen": (out / "C", "eval", "seen"), "P-unseen": (out / "C", "eval", "unseen")}
    ours = []
    for folder, d, g in groups.values():
        fig = _our_figs(load_evaluations(folder, (d,))[0], g, "mean", "S_d+t") or {}
        r = ratio(None if fig.get("cd") is None or fig.get("cd_icp") is None else fig["cd"] - fig["cd_icp"],
                  fig.get("cd"))
        ours.append("–" if r is None else number(r))
    rows = [[f"paper {m}"] + [f"{v:.2f}" for v in vals] for m, vals in published["tab:icp_imp"].items()]
    rows.append(["ours S_d+t"] + ours)
    return (["### Relative CD improvement after ICP, (CD - CD_ICP) / CD of the means "
             "(paper: Table tab:icp_imp)", ""] + markdown_table(["method"] + list(groups), rows))


def comparison_markdown(out, tasks=("A", "B", "C")) -> list[str]:
    """Markdown of our evaluation tables beside the paper's (:func:`paper_numbers`), for ``tasks``.

    Cells are "CD (CD after ICP)", CD x 100; "–" where a figure does not exist (not in
    the paper, or not evaluated yet).
    """
    published = paper_numbers()
    out = Path(out)
    lines = ["## Our figures beside the paper's", "",
             "Chamfer distance x 100 (after ICP in brackets). Each bold mean row is the mean the paper "
             "prints (over models, over categories or over images, as its name says), ours the same mean of "
             "the models we evaluated; the row below it, the other mean. '–': no figure (not in the paper, "
             "not computable from its rows, or not evaluated yet).", ""]
    if "A" in tasks:
        lines += _task_a(out, published)
    if "B" in tasks or "A" in tasks:
        lines += _contribution(out, tasks, published)
    if "B" in tasks:
        lines += _task_b(out, published)
    if "C" in tasks:
        lines += _task_c(out, published)
    if "A" in tasks or "C" in tasks:
        lines += _icp_improvement(out, published)
    return lines
