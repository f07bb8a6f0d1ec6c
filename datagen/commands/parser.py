"""``python -m datagen render|build|verify|inspect|export``.

Every command runs through :func:`common.errors.run_command`: a bad option, file
or folder is one line ``error: <culprit>: <problem>`` and exit status 2 (``--debug``
shows the traceback). Options and paths are checked before any work starts.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from common import limits
from common.errors import ArgumentParser, InputError, run_command, setup_logging
from common.files import check_folder, check_owned_folder, check_writable, publish_folder, remove_owned_folder
from common.options import add_options, from_args, option
from .settings import BuildOptions, CapsOptions, GTConfig, RenderCommand, RenderConfig

log = logging.getLogger("datagen")


def _write_render_folder(folder: Path, row: dict, ref, cfg, variant: str, args, stats: dict, degraded) -> None:
    """The shard and manifest of a one-model ``render`` into ``folder``."""
    from . import shards
    from .build import empty_shapes, shard_attrs
    from .mitsuba import variant_info

    cols = shards.stack_rows([row], [ref.key], [ref.category], [ref.split], empty_shapes(cfg))
    info = shards.write_shard(folder / shards.shard_name(0), cols, shard_attrs(cfg, variant))
    manifest = {
        "schema_version": shards.SCHEMA_VERSION,
        "name": "render",
        "complete": True,
        "config": {"render": cfg.to_dict(), "seed": int(args.seed), "shard_size": 1,
                   "strict_materials": bool(args.strict_materials)},
        "source": {"type": "model", "spec": args.mesh, "path": ref.path, "root": ref.root, "key": ref.key},
        "categories": {"seen": [ref.category]},
        "mitsuba": variant_info(),
        "shards": [info],
        "failures": [],
        "degraded": [{"key": ref.key, "reason": r} for r in degraded],
        "raycast_agreement": stats,
    }
    shards.write_manifest(folder, manifest)


#: What a ``render`` output folder may hold besides its manifest (``--force`` deletes only such a folder).
RENDER_FILES = ("shard-*.h5", "preview.png")


def cmd_render(args) -> int:
    from .build import add_mesh_columns, mesh_for_ref, parse_model_spec
    from .mitsuba import select_variant, variant_info
    from datagen.inspection.samples import sample_preview
    from .mitsuba.scene import freeze_long_lived
    from .render import add_check_columns, render_model

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "--out names a file, not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not args.force:
            raise InputError(out, "exists and is not empty (use --force to replace a folder render wrote)")
        check_owned_folder(out, "manifest.yaml", RENDER_FILES)
    check_writable(out, "--out")
    if not args.mesh.startswith("procedural/") or Path(args.mesh).exists():
        try:
            args.mesh.encode("utf-8")
        except UnicodeEncodeError:
            from .mesh import display_path

            raise InputError(display_path(args.mesh), "file name is not valid UTF-8 (rename it; build accepts "
                                                      "such names and records them with \\x escapes)") from None
        if not Path(args.mesh).is_file():
            raise InputError(args.mesh, "no such mesh file" if not Path(args.mesh).exists() else "not a file")
    if args.root is not None and not Path(args.root).is_dir():
        raise InputError("--root", f"{args.root} is not a folder")
    try:
        cfg = from_args(RenderConfig, args, gt=from_args(GTConfig, args))
    except ValueError as e:
        raise InputError("render settings", str(e)) from None
    try:
        ref = parse_model_spec(args.mesh, args.root)
    except (ValueError, KeyError) as e:
        raise InputError(args.mesh, str(e)) from None
    mesh = mesh_for_ref(ref, args.strict_materials)
    variant = select_variant()
    log.info("Mitsuba variant %s (%s)", variant, variant_info().get("reason", ""))
    freeze_long_lived()  # this process renders and exits
    row, stats = render_model(mesh, cfg, args.seed)
    add_mesh_columns(add_check_columns(row, stats), mesh)

    out.parent.mkdir(parents=True, exist_ok=True)
    for stale in out.parent.glob(out.name + ".partial-*"):  # left by a killed render
        log.info("removing leftover %s", stale)
        shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=out.name + ".partial-", dir=out.parent))
    # The preview is drawn in a second thread while the shard is written: PIL's zlib and
    # h5py's compression let each other run (measured: about 40 ms less than one after
    # the other). Fast zlib for the PNG: 20 ms less, 25% larger.
    try:
        with ThreadPoolExecutor(1) as pool:
            preview = pool.submit(lambda: sample_preview(row).save(tmp / "preview.png", compress_level=1))
            _write_render_folder(tmp, row, ref, cfg, variant, args, stats, mesh.degraded)
            preview.result()
        if out.exists() and any(out.iterdir()):
            remove_owned_folder(out, "manifest.yaml", RENDER_FILES)  # (checked again: it may have changed)
        publish_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    a = stats.get("view_depth_vs_raycast", {})
    c = stats.get("coord_depth_vs_raycast", {})
    for reason in mesh.degraded:
        print(f"degraded {ref.key}: {reason}")
    print(f"wrote {out} ({ref.key}, category {ref.category}): variant {variant}, silhouette IoU {stats.get('silhouette_iou', float('nan')):.4f}, "
          f"view_depth off {a.get('off_fraction', float('nan')):.4f}, coord off {c.get('off_fraction', float('nan')):.4f}, "
          f"{stats['timings']['total']:.2f} s")
    return 0


def cmd_build(args) -> int:
    from .build import build, check_build_args

    o = from_args(BuildOptions, args)
    check_build_args(o.out, jobs=o.jobs, limit=o.limit, backend=o.backend)
    for opt, path in (("--source-root", o.source_root), ("--catalogue", o.catalogue)):
        if path is not None and not Path(path).exists():
            raise InputError(opt, f"{path}: no such {'folder' if opt == '--source-root' else 'file'}")
    if o.source_root is not None and not Path(o.source_root).is_dir():
        raise InputError("--source-root", f"{o.source_root}: not a folder")
    if o.catalogue is not None and not Path(o.catalogue).is_file():
        raise InputError("--catalogue", f"{o.catalogue}: not a file")
    check_writable(o.out, "--out")
    m = build(o.name, o.out, source_root=o.source_root, jobs=o.jobs, backend=o.backend, scheduler=o.scheduler,
              limit=o.limit, catalogue=o.catalogue, progress=not o.quiet,
              strict_materials=True if o.strict_materials else None)
    rows = sum(s["rows"] for s in m["shards"])
    degraded = m.get("degraded", [])
    print(f"{o.out}: {rows} models in {len(m['shards'])} shards, {len(m['failures'])} failed, "
          f"{len(degraded)} degraded")
    for f in m["failures"]:
        print(f"  failed {f['key']}: {f['reason']}")
    for d in degraded:
        print(f"  degraded {d['key']}: {d['reason']}")
    return 1 if m["failures"] else 0


def cmd_verify(args) -> int:
    from .shards.verify import verify

    check_folder(args.dir, what="dataset folder")
    notes: list = []
    problems = verify(args.dir, checksums=not args.no_checksums, notes=notes)
    for n in notes:
        print(f"note: {n}")
    for p in problems:
        print(p)
    if problems:
        print(f"{args.dir}: {len(problems)} problem(s)")
        return 1
    print(f"{args.dir}: OK")
    return 0


def cmd_inspect(args) -> int:
    from datagen.inspection.samples import inspect

    check_folder(args.dir, what="dataset folder")
    if args.png is not None:
        check_writable(args.png, "--png", kind="file")
    print(inspect(args.dir, key=args.key, png=args.png))
    return 0


def cmd_export(args) -> int:
    from datagen.inspection.export import export

    check_folder(args.dir, what="dataset folder")
    out = check_writable(args.out, "--out")
    if out.is_dir() and any(out.iterdir()):
        raise InputError("--out", f"{out}: folder exists and is not empty")
    files = export(args.dir, args.key, args.out)
    print(f"wrote {len(files)} files to {args.out}")
    return 0


@dataclass(kw_only=True)
class VerifyCommand:
    dir: str = option(positional=True, help="a dataset folder")
    no_checksums: bool = option(False, help=(
        "skip the whole-file sha256 (the per-dataset and per-attribute checksums are still checked)"))


@dataclass(kw_only=True)
class InspectCommand:
    dir: str = option(positional=True, help="a dataset folder")
    key: str | None = option(None, default_text="none; with --png the first sample", help="the sample to describe")
    png: str | None = option(None, default_text="no picture", help="write the picture of the sample to this file")


@dataclass(kw_only=True)
class ExportCommand:
    dir: str = option(positional=True, help="a dataset folder")
    key: str = option(help="the sample to export")
    out: str = option(help="an empty or new folder for its files")


def main(argv=None) -> int:
    return run_command(_main, argv)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(logging.DEBUG if args.verbose else logging.INFO)
    if hasattr(args, "max_faces"):
        caps = from_args(CapsOptions, args)
        limits.raise_caps(faces=caps.max_faces, image_pixels=caps.max_texture_pixels, mesh_bytes=caps.max_mesh_bytes)
    return int(args.func(args) or 0)


def build_parser() -> ArgumentParser:
    """The ``python -m datagen`` command line, from the declarations of :mod:`datagen.settings` (no
    numba or Mitsuba import)."""
    p = ArgumentParser(prog="python -m datagen", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages (default: off)")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render one model into a one-model dataset folder")
    add_options(r, RenderCommand)
    settings = r.add_argument_group("render settings (datagen.settings.RenderConfig, GTConfig)")
    add_options(settings, RenderConfig)
    add_options(settings, GTConfig)
    add_options(r.add_argument_group("resource caps"), CapsOptions)
    r.set_defaults(func=cmd_render)

    b = sub.add_parser("build", help="build a dataset of the catalogue (data_manifest.yaml); rerun to resume")
    add_options(b, BuildOptions)
    add_options(b.add_argument_group("resource caps"), CapsOptions)
    b.set_defaults(func=cmd_build)

    v = sub.add_parser("verify", help="check checksums, schema, counts, values; non-zero exit on any problem")
    add_options(v, VerifyCommand)
    v.set_defaults(func=cmd_verify)

    i = sub.add_parser("inspect", help="summary table and a picture of one sample")
    add_options(i, InspectCommand)
    i.set_defaults(func=cmd_inspect)

    e = sub.add_parser("export", help="one sample as EXR / PNG / PLY / JSON")
    add_options(e, ExportCommand)
    e.set_defaults(func=cmd_export)
    return p
