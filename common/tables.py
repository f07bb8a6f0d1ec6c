"""Markdown tables: the one builder of the reports (``metrics.md``, ``report.md``, ``paper.md``)."""

from __future__ import annotations


def markdown_table(head, rows) -> list[str]:
    """Lines of a Markdown table: the header, the ``|---|`` rule, one line a row (cells
    written with ``str``), then an empty line."""
    out = ["| " + " | ".join(str(c) for c in head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out + [""]
