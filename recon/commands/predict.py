"""``python -m recon predict IMAGE --runs RUN... --out CLOUD.ply``: one RGB image to a coloured point cloud.

The command line of :func:`recon.prediction.predict` (the image's preparation, its mask
and the files written: see :mod:`recon.prediction`).
"""

from __future__ import annotations

import dataclasses

from common.errors import ArgumentParser
from common.options import from_args
from recon.cli import parser_of, run_cli
from recon.prediction import PredictOptions, predict


def main(argv=None) -> int:
    """Entry point of ``python -m recon predict``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv)


def _run(args) -> int:
    res = predict(**dataclasses.asdict(from_args(PredictOptions, args)))
    print(f"predict: {res['n_points']} points ({res['method']}) -> {res['ply']}, figure {res['png']}")
    return 0


def build_parser() -> ArgumentParser:
    return parser_of(PredictOptions, "python -m recon predict", __doc__)
