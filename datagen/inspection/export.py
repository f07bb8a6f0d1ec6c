"""``python -m datagen export DIR --key KEY --out FOLDER``: one sample in formats other tools read.

- ``view_depth_<i>.exr``: float32 OpenEXR, channel ``Z`` (camera z, 0 = empty), one per fixed view.
- ``coord_<i>.exr``: float32 OpenEXR, channels ``X``, ``Y``, ``Z`` (object frame) and ``A``
  (1 where valid), one per input view.
- ``rgb_<i>.png`` (RGBA, alpha = silhouette), ``view_texture_<i>.png``.
- ``points.ply``: binary little-endian PLY (``plyfile``) with float x, y, z and uchar red, green, blue.
- ``cameras.json``: K, the input and fixed world-to-camera matrices and the conventions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from common.files import publish_folder
from .samples import read_sample
from common.ply import write_ply


def write_exr(path, channels: dict[str, np.ndarray]) -> None:
    """Float32 OpenEXR with named channels (each (H, W))."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}) as f:
        f.write(str(path))


def export(folder, key: str, out) -> list[Path]:
    """Write the files of the module docstring into the new folder ``out`` (absent or empty).

    They are written into a temporary folder beside ``out`` that is renamed to ``out`` once
    complete, so a failure leaves nothing behind."""
    import shutil
    import tempfile

    key, row, attrs = read_sample(folder, key)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=out.name + ".partial-", dir=out.parent))
    try:
        names = [p.name for p in _write_sample(tmp, key, row, attrs)]
        publish_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / n for n in names]


def _write_sample(out: Path, key: str, row: dict, attrs: dict) -> list[Path]:
    from PIL import Image

    files = []
    for i, d in enumerate(row["view_depth"]):
        files.append(out / f"view_depth_{i}.exr")
        write_exr(files[-1], {"Z": d})
    for i, (c, m) in enumerate(zip(row["coord"], row["coord_mask"])):
        files.append(out / f"coord_{i}.exr")
        c = c.astype(np.float32)
        write_exr(files[-1], {"X": c[..., 0], "Y": c[..., 1], "Z": c[..., 2], "A": m.astype(np.float32)})
    for i, (rgb, m) in enumerate(zip(row["rgb"], row["mask"])):
        files.append(out / f"rgb_{i}.png")
        Image.fromarray(np.dstack([rgb, m.astype(np.uint8) * 255])).save(files[-1])
    for i, t in enumerate(row["view_texture"]):
        files.append(out / f"view_texture_{i}.png")
        Image.fromarray(t).save(files[-1])
    files.append(out / "points.ply")
    write_ply(files[-1], row["points"])
    cams = {
        "key": key,
        "K": np.asarray(attrs["K"]).tolist(),
        "resolution": int(attrs["resolution"]),
        "input_world_to_camera": np.asarray(row["in_extrinsic"]).tolist(),
        "fixed_world_to_camera": np.asarray(attrs["view_extrinsic"]).tolist(),
        "conventions": "OpenCV axes (x right, y down, z forward); x_cam = R @ x_obj + t; depth = camera z; "
                       "pixel (u, v) covers [u, u+1) x [v, v+1)",
    }
    files.append(out / "cameras.json")
    files[-1].write_text(json.dumps(cams, indent=1))
    return files
