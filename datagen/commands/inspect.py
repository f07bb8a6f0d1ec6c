"""``python -m datagen inspect DIR``: the summary table of a dataset folder and a picture of one
sample (:func:`datagen.inspection.inspect`)."""

from __future__ import annotations

from dataclasses import dataclass

from common.files import check_folder, check_writable
from common.options import option
from datagen.commands.shared import entry_points


@dataclass(kw_only=True)
class InspectCommand:
    dir: str = option(positional=True, help="a dataset folder")
    key: str | None = option(None, default_text="none; with --png the first sample", help="the sample to describe")
    png: str | None = option(None, default_text="no picture", help="write the picture of the sample to this file")


def _run(args) -> int:
    from datagen.inspection import inspect

    check_folder(args.dir, what="dataset folder")
    if args.png is not None:
        check_writable(args.png, "--png", kind="file")
    print(inspect(args.dir, key=args.key, png=args.png))
    return 0


build_parser, main = entry_points("inspect", (InspectCommand,), _run)
