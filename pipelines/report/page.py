"""``report.md``: the sections one after the other (:func:`write_report`)."""

from __future__ import annotations

import logging
from pathlib import Path

from common.files import atomic_write

from .artefacts import load_evaluations
from .cells import NON_FINITE, NON_FINITE_NOTE, not_available
from .sections import (section_ablation, section_dataset, section_examples, section_gap, section_oracle,
                       section_tables, section_timings, section_training)

log = logging.getLogger(__package__)  # the logger of pipelines.report


def write_report(out, *, title: str | None = None, state: dict | None = None, extra: list[str] | None = None,
                 n_examples: int = 3, n_data_examples: int = 2) -> Path:
    """Write ``out/report.md`` and the pictures beside it (``out/report_*.png``); return the md path.

    Args:
        out: a pipeline output folder (layout: :mod:`pipelines.report`).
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
        lambda: section_dataset(out, n_data_examples),
        lambda: section_training(out),
        lambda: section_tables(out, groups, methods, files),
        lambda: section_ablation(groups, methods) if files else
        ["## 4. Partial shape P_d against the completed shape S_d+t", "",
         not_available("the ablation", "no evaluation"), ""],
        lambda: section_oracle(out, groups),
        lambda: section_gap(out),
        lambda: section_examples(out, n_examples),
        lambda: section_timings(out, state),
    ]
    for make in sections:
        try:
            lines += make()
        except Exception as e:  # one broken artefact must not cost the whole report
            log.exception("report section failed")
            lines += [not_available("a section", f"{type(e).__name__}: {e}"), ""]
    if extra:
        lines += list(extra) + [""]
    text = "\n".join(lines)
    if NON_FINITE in text:
        text += "\n" + NON_FINITE_NOTE + "\n"
    path = out / "report.md"
    atomic_write(path, text)
    return path
