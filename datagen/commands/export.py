"""``python -m datagen export DIR --key KEY --out FOLDER``: one sample as EXR / PNG / PLY / JSON
(:func:`datagen.inspection.export.export`)."""

from __future__ import annotations

from dataclasses import dataclass

from common.errors import InputError
from common.files import check_folder, check_writable
from common.options import option
from datagen.commands.shared import entry_points


@dataclass(kw_only=True)
class ExportCommand:
    dir: str = option(positional=True, help="a dataset folder")
    key: str = option(help="the sample to export")
    out: str = option(help="an empty or new folder for its files")


def _run(args) -> int:
    from datagen.inspection.export import export

    check_folder(args.dir, what="dataset folder")
    out = check_writable(args.out, "--out")
    if out.is_dir() and any(out.iterdir()):
        raise InputError("--out", f"{out}: folder exists and is not empty")
    files = export(args.dir, args.key, args.out)
    print(f"wrote {len(files)} files to {args.out}")
    return 0


build_parser, main = entry_points("export", (ExportCommand,), _run)
