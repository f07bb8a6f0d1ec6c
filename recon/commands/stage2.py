"""``python -m recon stage2``: the completion nets' training data from a good and a bad 2D-3D net.

The command line of :func:`recon.data.stage2_build.make_stage2` (the scheme, the rows and the
measured gap: see :mod:`recon.data.stage2_build`).
"""

from __future__ import annotations

from dataclasses import dataclass

from common.errors import ArgumentParser
from common.options import from_args, option
from recon.commands.shared import parser_of, run_cli
from recon.data.stage2_build import Stage2Options, make_stage2


@dataclass(kw_only=True)
class Stage2Command:
    """The options of ``python -m recon stage2`` besides the :class:`~recon.data.stage2_build.Stage2Options` ones."""

    data: str = option(help="model build folder (manifest.yaml + shards)")
    good_run: str = option(flag="--good", help="run folder of the good 2D-3D net (val/test rows)")
    bad_run: str = option(flag="--bad", help="run folder of the bad 2D-3D net (train rows)")
    out: str = option(help="stage-2 output folder")


def main(argv=None) -> int:
    """Entry point of ``python -m recon stage2``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv)


def _run(args) -> int:
    command, opts = from_args(Stage2Command, args), from_args(Stage2Options, args, progress=True)
    m = make_stage2(command.data, command.good_run, command.bad_run, command.out, opts)
    print(f"stage2: {sum(m['rows'].values())} rows, {len(m['shards'])} shards -> {command.out}")
    for k, v in m["gap"]["figures"].items():
        print(f"  {k:12s} " + "  ".join(f"{n}={v[n]:.4f}" if v[n] is not None else f"{n}=-" for n in
                                        ("depth_mae", "coverage", "spurious", "coord_l1")))
    if m["failures"]:
        print(f"  {len(m['failures'])} source rows failed (see manifest)")
    return 0


def build_parser() -> ArgumentParser:
    return parser_of((Stage2Command, Stage2Options), "python -m recon stage2", __doc__)
