"""``python -m datagen render MESH --out FOLDER``: one model into a one-model dataset folder
(its shard, manifest and ``preview.png``)."""

from __future__ import annotations

import logging
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from common.errors import InputError
from common.files import check_owned_folder, check_writable, publish_folder, remove_owned_folder
from common.options import from_args
from datagen.commands.shared import entry_points
from datagen.settings import GTConfig, RenderCommand, RenderConfig

log = logging.getLogger("datagen")


def _write_render_folder(folder: Path, row: dict, ref, cfg, variant: str, args, stats: dict, degraded) -> None:
    """The shard and manifest of a one-model ``render`` into ``folder``."""
    from datagen import shards
    from datagen.build import empty_shapes, shard_attrs
    from datagen.mitsuba import variant_info

    cols = shards.stack_rows([row], [ref.key], [ref.category], [ref.split], empty_shapes(cfg))
    info = shards.write_shard(folder / shards.shard_name(0), cols, shard_attrs(cfg, variant))
    manifest = shards.ModelManifest.model_validate({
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
    })
    shards.write_manifest(folder, manifest)


#: What a ``render`` output folder may hold besides its manifest (``--force`` deletes only such a folder).
RENDER_FILES = ("shard-*.h5", "preview.png")


def _run(args) -> int:
    from datagen.build import add_mesh_columns, mesh_for_ref, parse_model_spec
    from datagen.mitsuba import select_variant, variant_info
    from datagen.inspection import sample_preview
    from datagen.mitsuba.scene import freeze_long_lived
    from datagen.render import add_check_columns, render_model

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
            from datagen.mesh import display_path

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


build_parser, main = entry_points(
    "render", (RenderCommand,), _run, caps=True,
    groups=(("render settings (datagen.settings.RenderConfig, GTConfig)", (RenderConfig, GTConfig)),))
