"""The report's table cells: a number, a Chamfer cell, a ratio, and the line of what is missing."""

from __future__ import annotations

import math

#: mark of a table cell whose value was not finite (None in the JSON)
NON_FINITE = "n/a\u2020"
NON_FINITE_NOTE = "\u2020 no finite value (e.g. every prediction of the category was empty)."


def not_available(what: str, why: str) -> str:
    return f"Not available: {what} ({why})."


def number(x, digits: int = 2) -> str:
    """A number for a table: fixed digits, :data:`NON_FINITE` for None / NaN / inf."""
    if x is None:
        return NON_FINITE
    try:
        v = float(x)
    except (TypeError, ValueError):
        return NON_FINITE
    return f"{v:.{digits}f}" if math.isfinite(v) else NON_FINITE


def cd_cell(fig: dict | None) -> str:
    """``"CD (CD after ICP)"`` of a figures dict of recon.evaluation (CD already x 100)."""
    if not fig:
        return NON_FINITE
    cell = number(fig.get("cd"))
    if "cd_icp" in fig:
        cell += f" ({number(fig.get('cd_icp'))})"
    return cell


def ratio(a, b) -> float | None:
    try:
        a, b = float(a), float(b)
    except (TypeError, ValueError):
        return None
    return a / b if math.isfinite(a) and math.isfinite(b) and b != 0 else None
