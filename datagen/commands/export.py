"""``python -m datagen export DIR --key KEY --out FOLDER``: one sample as EXR / PNG / PLY / JSON
(:func:`datagen.inspection.export.export`)."""

from __future__ import annotations

from dataclasses import dataclass

from common.errors import ArgumentParser, InputError
from common.files import check_folder, check_writable
from common.options import add_options, option
from datagen.commands.shared import command_parser, run_cli


@dataclass(kw_only=True)
class ExportCommand:
    dir: str = option(positional=True, help="a dataset folder")
    key: str = option(help="the sample to export")
    out: str = option(help="an empty or new folder for its files")


def build_parser() -> ArgumentParser:
    p = command_parser("export")
    add_options(p, ExportCommand)
    return p


def main(argv=None, *, verbose: bool = False) -> int:
    """Entry point of ``python -m datagen export``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv, verbose)


def _run(args) -> int:
    from datagen.inspection.export import export

    check_folder(args.dir, what="dataset folder")
    out = check_writable(args.out, "--out")
    if out.is_dir() and any(out.iterdir()):
        raise InputError("--out", f"{out}: folder exists and is not empty")
    files = export(args.dir, args.key, args.out)
    print(f"wrote {len(files)} files to {args.out}")
    return 0
