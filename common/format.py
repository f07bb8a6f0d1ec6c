"""How a duration and a size read in the commands' lines, reports and plans."""

from __future__ import annotations

import math


def duration(seconds, missing: str = "?") -> str:
    """``"4.7s"``, ``"45s"``, ``"3m07s"``, ``"2h05m"``, ``"3d04h"`` (tenths under 10 s); ``missing`` when
    ``seconds`` is not a finite number."""
    try:
        value = float(seconds)
    except (TypeError, ValueError):
        return missing
    if not math.isfinite(value):
        return missing
    value = max(value, 0.0)
    if round(value, 1) < 10:
        return f"{value:.1f}s"
    s = int(round(value))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    if s < 86400:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 86400}d{s % 86400 // 3600:02d}h"


def size(nbytes: float) -> str:
    """``"512 B"``, ``"3.2 kB"``, ``"1.5 GB"`` (powers of 1000)."""
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= f:
            return f"{nbytes / f:.1f} {unit}"
    return f"{nbytes:.0f} B"
