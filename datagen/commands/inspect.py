"""``python -m datagen inspect DIR``: the summary table of a dataset folder and a picture of one
sample (:func:`datagen.inspection.inspect`)."""

from __future__ import annotations

from dataclasses import dataclass

from common.errors import ArgumentParser
from common.files import check_folder, check_writable
from common.options import add_options, option
from datagen.commands.shared import command_parser, run_cli


@dataclass(kw_only=True)
class InspectCommand:
    dir: str = option(positional=True, help="a dataset folder")
    key: str | None = option(None, default_text="none; with --png the first sample", help="the sample to describe")
    png: str | None = option(None, default_text="no picture", help="write the picture of the sample to this file")


def build_parser() -> ArgumentParser:
    p = command_parser("inspect")
    add_options(p, InspectCommand)
    return p


def main(argv=None, *, verbose: bool = False) -> int:
    """Entry point of ``python -m datagen inspect``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv, verbose)


def _run(args) -> int:
    from datagen.inspection import inspect

    check_folder(args.dir, what="dataset folder")
    if args.png is not None:
        check_writable(args.png, "--png", kind="file")
    print(inspect(args.dir, key=args.key, png=args.png))
    return 0
