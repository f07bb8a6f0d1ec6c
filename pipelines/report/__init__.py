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

and writes one markdown page (:mod:`pipelines.report.page`) with these sections
(:mod:`pipelines.report.sections`): the dataset, training curves,
the per-category Chamfer tables (seen, unseen), the P_d against S_d+t ablation,
the oracle ceiling, the stage-2 gap, example reconstructions and the timings.
Every number on the page is read from those files; an artefact that is missing
gives a line starting with "Not available" instead of its section.

:func:`check_report` lists what is wrong with a written report (a referenced
picture missing or unreadable, a non-finite number in a table or in the JSON
artefacts); the pipelines' smoke tests expect an empty list.

Inside: :mod:`~pipelines.report.artefacts` (the readers of the folder's files),
:mod:`~pipelines.report.cells` (table cells), :mod:`~pipelines.report.figures` (the
pictures), :mod:`~pipelines.report.sections`, :mod:`~pipelines.report.page`
(:func:`write_report`), :mod:`~pipelines.report.check` (:func:`check_report`); this
package holds the names the other modules use.
"""

from .artefacts import dataset_summary, load_evaluations, read_json, read_loss_csv
from .cells import cd_cell, number, ratio
from .check import check_report
from .figures import render_points
from .page import write_report

__all__ = ["cd_cell", "check_report", "dataset_summary", "load_evaluations", "number", "ratio", "read_json",
           "read_loss_csv", "render_points", "write_report"]
