"""``python -m datagen inspect DIR``: a summary table of a dataset and a picture of one sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.pictures import colorize_coord, colorize_depth, grid, white_background

from .. import shards
from common.errors import InputError


def find_key(folder: Path, manifest: shards.Manifest, key: str | None):
    """(shard path, row, key) of ``key`` (or of the first row when None)."""
    for s in manifest.shards:
        path = folder / s.file
        with shards.open_shard(path) as f:
            keys = shards.decode_strings(f["key"][:])
        if key is None and keys:
            return path, 0, keys[0]
        if key in keys:
            return path, keys.index(key), key
    raise InputError("--key", f"no sample with key {key!r} in {folder}")


def read_sample(folder, key: str | None = None) -> tuple[str, dict, dict]:
    """(key, row dict of arrays, shard attrs) of one sample of a dataset folder."""
    folder = Path(folder)
    manifest = shards.read_manifest(folder)
    path, r, key = find_key(folder, manifest, key)
    with shards.open_shard(path) as f:
        row = {}
        for name in f:
            v = f[name][r]
            row[name] = v.decode() if isinstance(v, bytes) else v
        attrs = {k: f.attrs[k] for k in f.attrs}
    return key, row, attrs


def inspect(folder, key: str | None = None, png: str | None = None) -> str:
    """A text summary of the dataset; writes a picture of one sample to ``png`` when given."""
    folder = Path(folder)
    m = shards.read_manifest(folder)
    lines = [f"dataset {m.get('name')!r} in {folder}: schema {m.get('schema_version')}, "
             f"{'complete' if m.get('complete') else 'INCOMPLETE'}",
             f"mitsuba: {m.get('mitsuba', {}).get('variant', '?')}",
             f"render: {m.get('config', {}).get('render')}"]
    counts = m.get("counts", {})
    if counts:
        lines.append(f"{'category':14s} {'train':>6s} {'val':>6s} {'test':>6s}")
        for c, d in sorted(counts.items()):
            lines.append(f"{c:14s} {d.get('train', 0):6d} {d.get('val', 0):6d} {d.get('test', 0):6d}")
    for s in m["shards"]:  # an unreadable shard is refused here (ShardError naming it), not in a later read
        with shards.open_shard(folder / Path(str(s["file"])).name):
            pass
    total = sum(s["rows"] for s in m["shards"])
    size = sum(s.get("bytes", 0) for s in m["shards"])
    lines.append(f"{total} models in {len(m['shards'])} shards, {size / 1e6:.1f} MB "
                 f"({size / max(total, 1) / 1e6:.2f} MB per model)")
    ag = m.get("raycast_agreement", {})
    for k, v in ag.items():
        if isinstance(v, dict) and "mean" in v:
            lines.append(f"ray-cast check {k}: mean {v['mean']:.4f}, max {v['max']:.4f} over {v['n']} models")
    if m.get("failures"):
        lines.append(f"{len(m['failures'])} failed models:")
        lines += [f"  {f['key']}: {f['reason']}" for f in m["failures"]]
    if m.get("skipped"):
        lines.append(f"{len(m['skipped'])} source records skipped:")
        lines += [f"  {s['record']}: {s['reason']}" for s in m["skipped"]]
    if png:

        key, row, _ = read_sample(folder, key)
        import io

        from common.files import atomic_write

        buf = io.BytesIO()
        sample_preview(row).save(buf, format="PNG")
        atomic_write(png, buf.getvalue())
        lines.append(f"picture of {key} written to {png}"
                     + (": photo, mask and aligned object coordinates side by side, then the 8 fixed views"
                        if "photo_box" in row else ""))
        if "photo_mask_iou" in row:
            lines.append(f"  IoU of the aligned coordinates' mask with the photo's mask: {float(row['photo_mask_iou']):.4f}")
    elif key is not None:
        key, row, _ = read_sample(folder, key)
        lines.append(f"sample {key}:")
        for name, v in row.items():
            a = np.asarray(v)
            lines.append(f"  {name:18s} {str(a.shape):22s} {a.dtype}")
    return "\n".join(lines)


def sample_preview(row: dict, tile: int = 128):
    """The standard picture of one shard row: input RGB, their object coordinates, GT depth and texture.

    A photo row (a Pix3D build) shows the photo as prepared, its mask and the object
    coordinates aligned to it side by side."""
    rgb, mask = row["rgb"], row["mask"]
    coord, cmask = row["coord"], row["coord_mask"]
    vd, vt = row["view_depth"], row["view_texture"]
    lo = float(vd[vd > 0].min()) if (vd > 0).any() else None
    hi = float(vd[vd > 0].max()) if (vd > 0).any() else None
    if "photo_box" in row:  # a photograph (datagen.sources.pix3d_photos): photo, its mask and the aligned coordinates
        sil = np.repeat(np.where(mask[0], 0, 255).astype(np.uint8)[..., None], 3, axis=-1)
        first = [("photo / mask / aligned coords", [rgb[0], sil, colorize_coord(coord[0], cmask[0])])]
    else:
        first = [("input RGB", [white_background(rgb[i], mask[i]) for i in range(len(rgb))]),
                 ("object coords", [colorize_coord(coord[i], cmask[i]) for i in range(len(coord))])]
    rows = first + [
        ("GT depth (8)", [colorize_depth(vd[i], lo, hi) for i in range(len(vd))]),
        ("GT texture (8)", [white_background(vt[i], vd[i] > 0) for i in range(len(vt))]),
    ]
    return grid(rows, tile=tile)
