"""``python -m recon evaluate``: the method on the test models, in the paper's tables.

The command line of :func:`recon.evaluation.scoring.evaluate` (methods, metrics and the files
written: see :mod:`recon.evaluation.scoring`).
"""

from __future__ import annotations

from dataclasses import dataclass

from common.errors import ArgumentParser
from common.options import from_args, option
from recon.commands.shared import parser_of, run_cli
from recon.evaluation.report import format_figure
from recon.evaluation.scoring import EvaluateOptions, evaluate


@dataclass(kw_only=True)
class EvaluateCommand:
    """The options of ``python -m recon evaluate`` besides the
    :class:`~recon.evaluation.scoring.EvaluateOptions` ones."""

    data: str = option(help="model build folder (manifest.yaml + shards)")
    runs: list[str] = option(default_factory=list, nargs="*",
                             help="run folders (coord, mdcn, mtdcn; kinds read from them)")
    out: str = option(help="report folder (metrics.md, metrics.csv, metrics.json)")


def main(argv=None) -> int:
    """Entry point of ``python -m recon evaluate``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv, quiet=lambda args: not args.progress)


def _run(args) -> int:
    command, opts = from_args(EvaluateCommand, args), from_args(EvaluateOptions, args)
    report = evaluate(command.data, command.runs, command.out, opts)
    print(f"evaluate: {report['n_models']} models, methods {', '.join(report['methods']) or 'none'}"
          + (" + filter ablation" if opts.filter_ablation else "") + f" -> {command.out}")
    for g, grp in report["groups"].items():
        print(f"  {g:7s} CD x100 (mean over categories): " + ", ".join(
            f"{m} {format_figure(grp['mean'][m]['cd'])}" for m in report["methods"]))
    return 0


def build_parser() -> ArgumentParser:
    return parser_of((EvaluateCommand, EvaluateOptions), "python -m recon evaluate", __doc__)
