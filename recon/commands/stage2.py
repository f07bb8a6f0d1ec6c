"""``python -m recon stage2``: the completion nets' training data from a good and a bad 2D-3D net.

The command line of :func:`recon.stage2_data.make_stage2` (the scheme, the rows and the
measured gap: see :mod:`recon.stage2_data`).
"""

from __future__ import annotations

import dataclasses

from common.errors import ArgumentParser
from common.options import from_args
from recon.cli import parser_of, run_cli
from recon.stage2_data import Stage2Options, make_stage2


def main(argv=None) -> int:
    """Entry point of ``python -m recon stage2``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv)


def _run(args) -> int:
    opts = from_args(Stage2Options, args)
    m = make_stage2(**dataclasses.asdict(opts), progress=True)
    print(f"stage2: {sum(m['rows'].values())} rows, {len(m['shards'])} shards -> {opts.out}")
    for k, v in m["gap"]["figures"].items():
        print(f"  {k:12s} " + "  ".join(f"{n}={v[n]:.4f}" if v[n] is not None else f"{n}=-" for n in
                                        ("depth_mae", "coverage", "spurious", "coord_l1")))
    if m["failures"]:
        print(f"  {len(m['failures'])} source rows failed (see manifest)")
    return 0


def build_parser() -> ArgumentParser:
    return parser_of(Stage2Options, "python -m recon stage2", __doc__)
