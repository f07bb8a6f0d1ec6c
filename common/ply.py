"""Coloured point clouds as PLY files that MeshLab and Open3D open."""

from __future__ import annotations

import numpy as np

from .pointview import GREY


#: the uint8 grey of points without colours, as in the pictures
PLY_GREY = round(GREY * 255)


def write_ply(path, points: np.ndarray) -> None:
    """(N, 6) xyz + rgb in [0, 1] (or (N, 3), written grey) to a binary little-endian PLY
    (``plyfile``) with float x, y, z and uchar red, green, blue, that MeshLab and Open3D open."""
    from plyfile import PlyData, PlyElement

    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] not in (3, 6):
        raise ValueError(f"write_ply({path}): points must be (N, 3) or (N, 6), got {pts.shape}")
    rec = np.empty(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                    ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    c = np.clip(np.round(pts[:, 3:6] * 255), 0, 255).astype(np.uint8) if pts.shape[1] == 6 else PLY_GREY
    rec["red"], rec["green"], rec["blue"] = (c[:, k] if pts.shape[1] == 6 else c for k in range(3))
    PlyData([PlyElement.describe(rec, "vertex")], byte_order="<").write(str(path))
