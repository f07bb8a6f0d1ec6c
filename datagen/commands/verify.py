"""``python -m datagen verify DIR``: checksums, schema, counts and values of a dataset folder
(:func:`datagen.shards.verify.verify`); non-zero exit on any problem."""

from __future__ import annotations

from dataclasses import dataclass

from common.files import check_folder
from common.options import option
from datagen.commands.shared import entry_points


@dataclass(kw_only=True)
class VerifyCommand:
    dir: str = option(positional=True, help="a dataset folder")
    no_checksums: bool = option(False, help=(
        "skip the whole-file sha256 (the per-dataset and per-attribute checksums are still checked)"))


def _run(args) -> int:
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


build_parser, main = entry_points("verify", (VerifyCommand,), _run)
