"""The paper's own mean rows recomputed from its per-category rows by the one aggregation the
evaluation uses (recon.evaluation.means.table_mean), with the kind of mean each table declares
in pipelines/paper_numbers.yaml (whose figures tests/pipelines/test_paper.py checks against the
paper's TeX at ../shared/reference/paper.tex).

* ShapeNet seen (tab:shapenet-seen, tab:contribution): over test models, each category weighted
  by the 3D-R2N2 test split's count (R2N2_TEST_COUNTS); 3D-R2N2's and PSGN's columns, figures
  the paper takes from 3D-LMNet's paper, are means over categories.
* ShapeNet unseen (tab:shapenet-unseen): over categories.
* Pix3D (tab:pix3d-seen-unseen, 1,024 points; the supplementary's tab:pix3d_dense, 40,000): over
  images. The paper gives no count per category, only the totals (4476 seen, 1048 unseen), so
  the counts are fitted here: a non-negative least-squares fit (scipy.optimize.nnls) of the
  counts n_c to every column of both Pix3D tables that has a mean, i.e. the equations
  sum_c n_c (x_cj - mean_j) = 0, one per column j, with sum_c n_c = the paper's total (weighted
  1000 times over), the counts then rounded to whole images. The fit gives 2745 chairs, 1062
  sofas, 668 tables (4475; with the total left free: 2745, 1061, 671); 382 beds, 126 bookcases,
  275 desks, 61 misc, 46 tools, 157 wardrobes (1047); largest residual over the 18 columns of
  each group 0.047 (seen) and 0.005 (unseen).

"Within rounding" for ShapeNet: each printed cell is rounded to 0.01, so the mean of the printed
cells is off by at most 0.005 from the mean of the exact figures, and the printed mean rounds
that by another 0.005: at most 0.01 in all.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.comparison import paper_numbers
from recon.evaluation.means import R2N2_TEST_COUNTS, table_mean

ROUNDING = 0.01 + 1e-9
PIX3D_TOLERANCE = 0.05
#: the paper's totals of the Pix3D test images kept ("4476 ... seen categories, and 1048 from unseen")
PIX3D_TOTALS = {"seen": 4476, "unseen": 1048}


def _columns(rows: dict, methods) -> list[tuple[str, int, dict, float]]:
    """``(method, 0 = CD / 1 = after ICP, {category: figure}, printed mean)`` of every column with a mean."""
    out = []
    for j, m in enumerate(methods):
        for k in (0, 1):
            printed = rows["mean"][j][k]
            if printed is not None:
                out.append((m, k, {c: r[j][k] for c, r in rows.items() if c != "mean"}, printed))
    return out


def _kind(table: dict, method: str) -> str:
    return (table.get("mean_by_method") or {}).get(method, table["mean"])


def _check_columns(name: str, kind: str, n_columns: int, counts=None) -> tuple[dict, list]:
    """Every mean row of the paper's table ``name`` (its kind of mean: ``kind``) recomputed from its
    category rows within rounding; the table and its columns."""
    table = paper_numbers()[name]
    assert table["mean"] == kind
    cols = _columns(table["rows"], table["methods"])
    assert len(cols) == n_columns
    for m, k, values, printed in cols:
        got = table_mean(values, _kind(table, m), counts)
        assert abs(got - printed) <= ROUNDING, (m, k, _kind(table, m), got, printed)
    return table, cols


def test_shapenet_seen_means_are_over_models():
    table, cols = _check_columns("tab:shapenet-seen", "models", 8, R2N2_TEST_COUNTS)
    # the authors' and 3D-LMNet's means are not the means over categories (e.g. S_d+t 4.31 for 3.91)
    for m, k, values, printed in cols:
        if _kind(table, m) == "models":
            assert abs(table_mean(values, "categories") - printed) > 0.05, (m, k)
    i = table["methods"].index("Ours-S_d+t")
    values = {c: r[i][0] for c, r in table["rows"].items() if c != "mean"}
    assert round(table_mean(values, "models", R2N2_TEST_COUNTS), 3) == 3.906
    assert round(table_mean(values, "categories"), 2) == 4.31


def test_contribution_means_are_over_models():
    table = paper_numbers()["tab:contribution"]
    assert table["mean"] == "models"
    rows = table["multi"]
    for k, name in enumerate(("P_d", "Ours-S_d+t")):
        values = {c: v[k] for c, v in rows.items() if c != "mean"}
        got = table_mean(values, "models", R2N2_TEST_COUNTS)
        assert abs(got - rows["mean"][k]) <= ROUNDING, (name, got)


def test_shapenet_unseen_means_are_over_categories():
    _check_columns("tab:shapenet-unseen", "categories", 6)


def fitted_pix3d_counts(group: str) -> dict[str, int]:
    """Images per category of ``group``, fitted to every column of the paper's two Pix3D tables
    (the module docstring says how)."""
    from scipy.optimize import nnls

    published = paper_numbers()
    cats = [c for c in published["tab:pix3d-seen-unseen"][group] if c != "mean"]
    eqs = []
    for label in ("tab:pix3d-seen-unseen", "tab:pix3d_dense"):
        table = published[label]
        assert table["mean"] == "images" and [c for c in table[group] if c != "mean"] == cats
        for _, _, values, printed in _columns(table[group], table["methods"]):
            eqs.append([values[c] - printed for c in cats])
    a = np.vstack([np.asarray(eqs), 1000.0 * np.ones(len(cats))])
    b = np.r_[np.zeros(len(eqs)), 1000.0 * PIX3D_TOTALS[group]]
    n, _ = nnls(a, b)
    return {c: int(round(x)) for c, x in zip(cats, n)}


@pytest.mark.parametrize("group", ["seen", "unseen"])
def test_pix3d_means_are_over_images(group):
    counts = fitted_pix3d_counts(group)
    assert abs(sum(counts.values()) - PIX3D_TOTALS[group]) <= 2
    want = ({"chair": 2745, "sofa": 1062, "table": 668} if group == "seen" else
            {"bed": 382, "bookcase": 126, "desk": 275, "misc": 61, "tool": 46, "wardrobe": 157})
    assert all(abs(counts[c] - n) <= 3 for c, n in want.items()), counts
    published = paper_numbers()
    worst = 0.0
    for label in ("tab:pix3d-seen-unseen", "tab:pix3d_dense"):
        table = published[label]
        cols = _columns(table[group], table["methods"])
        assert len(cols) == 9
        for m, k, values, printed in cols:
            got = table_mean(values, "images", counts)
            worst = max(worst, abs(got - printed))
            assert abs(got - printed) <= PIX3D_TOLERANCE, (label, m, k, got, printed)
    assert worst <= (0.05 if group == "seen" else 0.01)
    # e.g. 3D-LMNet's mean-seen: 9.73 printed, 10.30 over categories
    lm = published["tab:pix3d-seen-unseen"]
    i = lm["methods"].index("3D-LMNet")
    if group == "seen":
        values = {c: r[i][0] for c, r in lm["seen"].items() if c != "mean"}
        assert round(table_mean(values, "categories"), 2) == 10.30


def test_icp_improvements_are_those_of_the_mean_rows():
    """tab:icp_imp, (CD - CD after ICP) / CD of the mean rows, from the means recomputed above."""
    published = paper_numbers()
    tables = [("tab:shapenet-seen", "rows"), ("tab:shapenet-unseen", "rows"), ("tab:pix3d-seen-unseen", "seen"),
              ("tab:pix3d-seen-unseen", "unseen")]
    for method, printed in published["tab:icp_imp"].items():
        for (label, part), want in zip(tables, printed):
            table = published[label]
            j = table["methods"].index(method)
            counts = fitted_pix3d_counts(part) if table["mean"] == "images" else R2N2_TEST_COUNTS
            rows = table[part]
            cd, icp = (table_mean({c: r[j][k] for c, r in rows.items() if c != "mean"}, _kind(table, method), counts)
                       for k in (0, 1))
            assert abs((cd - icp) / cd - want) <= 0.006, (method, label, part, (cd - icp) / cd, want)
