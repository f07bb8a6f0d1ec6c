"""``python -m recon predict IMAGE --runs RUN... --out CLOUD.ply``: one RGB image to a coloured point cloud.

The command line of :func:`recon.inference.image_to_cloud.predict` (the image's preparation, its
mask and the files written: see :mod:`recon.inference.image_to_cloud`).
"""

from __future__ import annotations

from dataclasses import dataclass

from common.errors import ArgumentParser
from common.options import from_args, option
from recon.commands.shared import parser_of, run_cli
from recon.inference.image_to_cloud import PredictOptions, predict


@dataclass(kw_only=True)
class PredictCommand:
    """The options of ``python -m recon predict`` besides the
    :class:`~recon.inference.image_to_cloud.PredictOptions` ones."""

    image: str = option(positional=True, help="input image (PNG or JPEG, RGB or RGBA)")
    runs: list[str] = option(nargs="+", help="run folders: coord, and optionally mdcn and mtdcn")
    out: str = option(help="output point cloud (.ply); a .png figure is written beside it")


def main(argv=None) -> int:
    """Entry point of ``python -m recon predict``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv)


def _run(args) -> int:
    command = from_args(PredictCommand, args)
    res = predict(command.image, command.runs, command.out, from_args(PredictOptions, args))
    print(f"predict: {res['n_points']} points ({res['method']}) -> {res['ply']}, figure {res['png']}")
    return 0


def build_parser() -> ArgumentParser:
    return parser_of((PredictCommand, PredictOptions), "python -m recon predict", __doc__)
