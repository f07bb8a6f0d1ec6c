"""``python -m datagen render|build|verify|inspect|export``.

Every command runs through :func:`datagen.errors.run_command`: a bad option, file
or folder is one line ``error: <culprit>: <problem>`` and exit status 2 (``--debug``
shows the traceback). Options and paths are checked before any work starts.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from . import limits
from .errors import ArgumentParser, InputError, int_in, run_command
from .files import check_folder, check_owned_folder, check_writable, publish_folder, remove_owned_folder
from .mitsuba import DEFAULT_SAMPLER, SAMPLERS

log = logging.getLogger("datagen")

_STRICT_HELP = ("refuse a model whose MTL file or texture image is missing, instead of rendering it with the "
                "default material (its Kd, else grey 0.7) and recording it as degraded")


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")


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
    from .groundtruth import GTConfig
    from .mitsuba import select_variant, variant_info
    from .preview import sample_preview
    from .render import RenderConfig, add_check_columns, render_model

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
    extra = {} if args.check_stride is None else {"check_stride": args.check_stride}
    try:
        cfg = RenderConfig(views=args.views, resolution=args.res, spp=args.spp, sampler=args.sampler, points=args.points,
                           gt=GTConfig(method=args.gt, U=args.U), **extra)
    except ValueError as e:
        raise InputError("render settings", str(e)) from None
    try:
        ref = parse_model_spec(args.mesh, args.root)
    except (ValueError, KeyError) as e:
        raise InputError(args.mesh, str(e)) from None
    mesh = mesh_for_ref(ref, args.strict_materials)
    variant = select_variant()
    log.info("Mitsuba variant %s (%s)", variant, variant_info().get("reason", ""))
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

    check_build_args(args.out, jobs=args.jobs, limit=args.limit, backend=args.backend)
    for opt, path in (("--source-root", args.source_root), ("--catalogue", args.catalogue)):
        if path is not None and not Path(path).exists():
            raise InputError(opt, f"{path}: no such {'folder' if opt == '--source-root' else 'file'}")
    if args.source_root is not None and not Path(args.source_root).is_dir():
        raise InputError("--source-root", f"{args.source_root}: not a folder")
    if args.catalogue is not None and not Path(args.catalogue).is_file():
        raise InputError("--catalogue", f"{args.catalogue}: not a file")
    check_writable(args.out, "--out")
    m = build(args.name, args.out, source_root=args.source_root, jobs=args.jobs, backend=args.backend,
              scheduler=args.scheduler, limit=args.limit, catalogue=args.catalogue, progress=not args.quiet,
              strict_materials=True if args.strict_materials else None)
    rows = sum(s["rows"] for s in m["shards"])
    degraded = m.get("degraded", [])
    print(f"{args.out}: {rows} models in {len(m['shards'])} shards, {len(m['failures'])} failed, "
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
    from .inspection import inspect

    check_folder(args.dir, what="dataset folder")
    if args.png is not None:
        check_writable(args.png, "--png", kind="file")
    print(inspect(args.dir, key=args.key, png=args.png))
    return 0


def cmd_export(args) -> int:
    from .export import export

    check_folder(args.dir, what="dataset folder")
    out = check_writable(args.out, "--out")
    if out.is_dir() and any(out.iterdir()):
        raise InputError("--out", f"{out}: folder exists and is not empty")
    files = export(args.dir, args.key, args.out)
    print(f"wrote {len(files)} files to {args.out}")
    return 0


def _caps_options(p) -> None:
    p.add_argument("--max-faces", type=int_in(1), default=None,
                   help=f"raise the triangle cap of one model (default {limits.FACES.default:,}; "
                        f"or {limits.FACES.env})")
    p.add_argument("--max-texture-pixels", type=int_in(1), default=None,
                   help=f"raise the texture pixel cap (default {limits.IMAGE_PIXELS.default:,}; "
                        f"or {limits.IMAGE_PIXELS.env})")
    p.add_argument("--max-mesh-bytes", type=int_in(1), default=None,
                   help=f"raise the mesh file size cap (default {limits.MESH_BYTES.default:,}; "
                        f"or {limits.MESH_BYTES.env})")


def _range(key: str):
    _, lo, hi = limits.RENDER_RANGES[key]
    return int_in(lo, hi)


def main(argv=None) -> int:
    return run_command(_main, argv)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    _setup_logging(args.verbose)
    if hasattr(args, "max_faces"):
        limits.raise_caps(faces=args.max_faces, image_pixels=args.max_texture_pixels, mesh_bytes=args.max_mesh_bytes)
    return int(args.func(args) or 0)


def build_parser() -> ArgumentParser:
    """The ``python -m datagen`` command line (its render defaults are RenderConfig's; a test checks)."""
    p = ArgumentParser(prog="python -m datagen", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render one model into a one-model dataset folder")
    r.add_argument("mesh", help="a mesh file (OBJ/PLY/OFF/GLB/GLTF/STL) or procedural/<category>/<index>[/<seed>]")
    r.add_argument("--out", required=True)
    r.add_argument("--views", type=_range("views"), default=8)
    r.add_argument("--res", type=_range("resolution"), default=256)
    r.add_argument("--spp", type=_range("spp"), default=16, help="samples per pixel of the RGB views")
    r.add_argument("--sampler", choices=SAMPLERS, default=DEFAULT_SAMPLER,
                   help="Mitsuba sampler of the RGB views (bench/image_quality.py compares them)")
    r.add_argument("--points", type=_range("points"), default=100_000)
    r.add_argument("--seed", type=int_in(0, 2**63 - 1), default=0)
    r.add_argument("--gt", choices=["dense", "paper", "raycast"], default="dense",
                   help="ground-truth maps: see-through-corrected projection (default), the paper's plain recipe, "
                        "or exact ray casts")
    r.add_argument("--U", type=_range("U"), default=50, help="sub-pixel buffer size of the ground-truth projection")
    r.add_argument("--check-stride", type=_range("check_stride"), default=None,
                   help="the ray-traced check casts through every N-th row and column (1: every pixel; "
                        "the figures in the manifest are then exact rather than a 1 / N**2 sample; default 4)")
    r.add_argument("--root", default=None,
                   help="folder the model may read its MTL and textures from, and its key is relative to "
                        "(default: the ShapeNetCore model folder for <synset>/<id>/model.obj and "
                        "<synset>/<id>/models/model_normalized.obj, else the mesh file's folder)")
    r.add_argument("--strict-materials", action="store_true", help=_STRICT_HELP)
    r.add_argument("--force", action="store_true",
                   help="replace an output folder that render wrote (refused for any other folder)")
    _caps_options(r)
    r.set_defaults(func=cmd_render)

    b = sub.add_parser("build", help="build a dataset of the catalogue (data_manifest.yaml); rerun to resume")
    b.add_argument("name")
    b.add_argument("--out", required=True)
    b.add_argument("--source-root", default=None, help="ShapeNetCore / Pix3D / mesh folder root")
    b.add_argument("--jobs", type=int_in(1, 1024), default=1)
    b.add_argument("--backend", choices=["loky", "dask"], default="loky")
    b.add_argument("--scheduler", default=None, help="address of a dask.distributed scheduler (tcp://host:8786)")
    b.add_argument("--limit", type=int_in(1), default=None, help="at most N models per category")
    b.add_argument("--catalogue", default=None, help="another catalogue file instead of data_manifest.yaml")
    b.add_argument("--quiet", action="store_true")
    b.add_argument("--strict-materials", action="store_true",
                   help=_STRICT_HELP + " (or the catalogue entry's strict_materials: true)")
    _caps_options(b)
    b.set_defaults(func=cmd_build)

    v = sub.add_parser("verify", help="check checksums, schema, counts, values; non-zero exit on any problem")
    v.add_argument("dir")
    v.add_argument("--no-checksums", action="store_true",
                   help="skip the whole-file sha256 (the per-dataset and per-attribute checksums are still checked)")
    v.set_defaults(func=cmd_verify)

    i = sub.add_parser("inspect", help="summary table and a picture of one sample")
    i.add_argument("dir")
    i.add_argument("--key", default=None)
    i.add_argument("--png", default=None)
    i.set_defaults(func=cmd_inspect)

    e = sub.add_parser("export", help="one sample as EXR / PNG / PLY / JSON")
    e.add_argument("dir")
    e.add_argument("--key", required=True)
    e.add_argument("--out", required=True)
    e.set_defaults(func=cmd_export)
    return p
