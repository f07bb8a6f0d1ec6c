"""What is wrong with a written report (:func:`check_report`)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from .artefacts import EVAL_DIRS, ORACLE_DIRS
from .cells import NON_FINITE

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
