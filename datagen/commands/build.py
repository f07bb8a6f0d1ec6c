"""``python -m datagen build NAME --out FOLDER``: a dataset of the catalogue (:func:`datagen.build.build`);
a rerun into the folder resumes it."""

from __future__ import annotations

from pathlib import Path

from common.errors import ArgumentParser, InputError
from common.files import check_writable
from common.options import add_options, from_args
from datagen.commands.shared import add_caps, command_parser, run_cli
from datagen.settings import BuildCommand, BuildOptions


def build_parser() -> ArgumentParser:
    p = command_parser("build")
    add_options(p, BuildCommand)
    add_options(p, BuildOptions)
    add_caps(p)
    return p


def main(argv=None, *, verbose: bool = False) -> int:
    """Entry point of ``python -m datagen build``: expected failures are one line, exit status 2."""
    return run_cli(build_parser, _run, argv, verbose)


def _run(args) -> int:
    from datagen.build import build, check_build_args

    c, o = from_args(BuildCommand, args), from_args(BuildOptions, args)
    check_build_args(c.out, o)
    for opt, path in (("--source-root", o.source_root), ("--catalogue", o.catalogue)):
        if path is not None and not Path(path).exists():
            raise InputError(opt, f"{path}: no such {'folder' if opt == '--source-root' else 'file'}")
    if o.source_root is not None and not Path(o.source_root).is_dir():
        raise InputError("--source-root", f"{o.source_root}: not a folder")
    if o.catalogue is not None and not Path(o.catalogue).is_file():
        raise InputError("--catalogue", f"{o.catalogue}: not a file")
    check_writable(c.out, "--out")
    m = build(c.name, c.out, o)
    rows = sum(s["rows"] for s in m["shards"])
    degraded = m.get("degraded", [])
    print(f"{c.out}: {rows} models in {len(m['shards'])} shards, {len(m['failures'])} failed, "
          f"{len(degraded)} degraded")
    for f in m["failures"]:
        print(f"  failed {f['key']}: {f['reason']}")
    for d in degraded:
        print(f"  degraded {d['key']}: {d['reason']}")
    return 1 if m["failures"] else 0
