"""``python -m datagen build NAME --out FOLDER``: a dataset of the catalogue (:func:`datagen.build.build`);
a rerun into the folder resumes it."""

from __future__ import annotations

from pathlib import Path

from common.errors import InputError
from common.files import check_writable
from common.options import from_args
from datagen.commands.shared import entry_points
from datagen.settings import BuildCommand, BuildOptions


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


build_parser, main = entry_points("build", (BuildCommand, BuildOptions), _run, caps=True)
