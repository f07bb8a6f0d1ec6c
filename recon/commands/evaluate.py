"""``python -m recon evaluate``: the method on the test models, in the paper's tables.

The command line of :func:`recon.evaluation.evaluate` (methods, metrics and the files
written: see :mod:`recon.evaluation`).
"""

from __future__ import annotations

import dataclasses

from common.errors import ArgumentParser
from common.options import from_args
from recon.cli import parser_of, run_cli
from recon.evaluation import EvaluateOptions, evaluate, format_figure


def main(argv=None) -> int:
    """Entry point of ``python -m recon evaluate``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv, quiet=lambda args: not args.progress)


def _run(args) -> int:
    opts = from_args(EvaluateOptions, args)
    report = evaluate(**dataclasses.asdict(opts))
    print(f"evaluate: {report['n_models']} models, methods {', '.join(report['methods']) or 'none'}"
          + (" + filter ablation" if opts.filter_ablation else "") + f" -> {opts.out}")
    for g, grp in report["groups"].items():
        print(f"  {g:7s} CD x100 (mean over categories): " + ", ".join(
            f"{m} {format_figure(grp['mean'][m]['cd'])}" for m in report["methods"]))
    return 0


def build_parser() -> ArgumentParser:
    return parser_of(EvaluateOptions, "python -m recon evaluate", __doc__)
