"""``python -m datagen verify DIR``: checksums, schema, counts and values of a dataset folder
(:func:`datagen.shards.verify.verify`); non-zero exit on any problem."""

from __future__ import annotations

from dataclasses import dataclass

from common.files import check_folder
from common.options import add_options, option

HELP = "check checksums, schema, counts, values; non-zero exit on any problem"


@dataclass(kw_only=True)
class VerifyCommand:
    dir: str = option(positional=True, help="a dataset folder")
    no_checksums: bool = option(False, help=(
        "skip the whole-file sha256 (the per-dataset and per-attribute checksums are still checked)"))


def add_arguments(p) -> None:
    add_options(p, VerifyCommand)


def run(args) -> int:
    from datagen.shards.verify import verify

    check_folder(args.dir, what="dataset folder")
    problems = verify(args.dir, checksums=not args.no_checksums)
    for p in problems:
        print(p)
    if problems:
        print(f"{args.dir}: {len(problems)} problem(s)")
        return 1
    print(f"{args.dir}: OK")
    return 0
