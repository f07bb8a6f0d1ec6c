"""Pictures of point clouds: the one point renderer of the package.

:func:`render_points` projects the points (:func:`common.projection.project_points`,
U = 1, a true z-test), optionally fills see-through holes (:func:`fill_see_through`),
splats every pixel's point over a neighbourhood (the nearest point winning each
pixel), optionally darkens colours with depth, and returns a uint8 image. The
procedural shape previews, the clouds of ``recon predict`` / evaluation pictures and
the report figures all draw through it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from common import camera

#: colour (in [0, 1]) of points that have none
GREY = 200.0 / 255.0


def splat_offsets(splat: int | Sequence[tuple[int, int]]) -> list[tuple[int, int]]:
    """The (dy, dx) pixel offsets a point also covers, its own pixel excluded.

    An int ``r`` is a disc of radius ``r`` (offsets with dy^2 + dx^2 <= r^2 + r, row by
    row; 0: the point's pixel only); a sequence of (dy, dx) pairs is taken as given
    (e.g. ``((0, 1), (1, 0), (1, 1))``: a 2 x 2 square down and to the right).
    """
    if isinstance(splat, (int, np.integer)):
        r = int(splat)
        if r < 0:
            raise ValueError(f"splat must be >= 0, got {splat}")
        return [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)
                if (dy, dx) != (0, 0) and dy * dy + dx * dx <= r * r + r]
    return [(int(dy), int(dx)) for dy, dx in splat]


def _shift(a: np.ndarray, dy: int, dx: int, fill) -> np.ndarray:
    """``out[v, u] = a[v - dy, u - dx]`` (fill outside)."""
    H, W = a.shape[:2]
    out = np.full_like(a, fill)
    ys, yd = (slice(0, H - dy), slice(dy, H)) if dy >= 0 else (slice(-dy, H), slice(0, H + dy))
    xs, xd = (slice(0, W - dx), slice(dx, W)) if dx >= 0 else (slice(-dx, W), slice(0, W + dx))
    out[yd, xd] = a[ys, xs]
    return out


def fill_see_through(depth: np.ndarray, index: np.ndarray, tol: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """Clean-up of a point projection for pictures: (H, W) depth (0 = empty) and index ->
    (depth, index) where a pixel that is empty with at least 5 of its 8 neighbours filled,
    or lies more than ``tol`` behind its nearest neighbour, takes that neighbour's point."""
    H, W = depth.shape
    d = np.where(depth > 0, depth, np.inf)
    pad = np.pad(d, 1, constant_values=np.inf)
    ipad = np.pad(index, 1, constant_values=-1)
    best = np.full((H, W), np.inf)
    best_i = np.full((H, W), -1, dtype=np.int64)
    count = np.zeros((H, W), dtype=int)
    for dy in range(3):
        for dx in range(3):
            if dy == 1 and dx == 1:
                continue
            nd = pad[dy : dy + H, dx : dx + W]
            ni = ipad[dy : dy + H, dx : dx + W]
            count += np.isfinite(nd)
            closer = nd < best
            best[closer] = nd[closer]
            best_i[closer] = ni[closer]
    empty = ~np.isfinite(d)
    fix = (empty & (count >= 5)) | (~empty & (d > best + tol))
    out, out_d = index.copy(), np.array(depth, copy=True)
    out[fix] = best_i[fix]
    out_d[fix] = best[fix]
    return out_d, out


def render_points(points, extrinsic, res: int = 128, K=None, *, colors=None,
                  splat: int | Sequence[tuple[int, int]] = 0, shade: bool = False, fill_holes: bool = False,
                  background=(255, 255, 255)) -> np.ndarray:
    """A picture of a (coloured) point cloud by point projection.

    Args:
        points: (N, 6) float xyz (object frame) + rgb in [0, 1], or (N, 3).
        extrinsic: (4, 4) world-to-camera. res: image size in pixels.
        K: (3, 3) intrinsics, default ``common.camera.intrinsics(res)``.
        colors: (N, 3) per-point colours overriding those of ``points``: float in [0, 1]
            (rounded to uint8) or uint8 (used as they are). Default: the rgb of ``points``,
            else :data:`GREY`.
        splat: see :func:`splat_offsets` (0: one pixel per point).
        shade: darken colours with distance (up to 40 % at the farthest drawn pixel)
            so that shapes read without lighting.
        fill_holes: apply :func:`fill_see_through` to the projection first.
        background: uint8 colour of empty pixels.

    Returns:
        (res, res, 3) uint8 image.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (3, 6):
        raise ValueError(f"render_points: points must be (N, 3) or (N, 6), got {pts.shape}")
    E = np.asarray(extrinsic, dtype=np.float64)
    if E.shape != (4, 4):
        raise ValueError(f"render_points: extrinsic must be (4, 4), got {E.shape}")
    if int(res) != res or res < 1:
        raise ValueError(f"render_points: res must be a positive int, got {res}")
    offsets = splat_offsets(splat)
    if colors is None:
        colors = pts[:, 3:6] if pts.shape[1] == 6 else np.full((len(pts), 3), GREY)
    colors = np.asarray(colors)
    if colors.shape != (len(pts), 3):
        raise ValueError(f"render_points: colors must be ({len(pts)}, 3), got {colors.shape}")
    res = int(res)
    img = np.empty((res, res, 3), dtype=np.uint8)
    img[:] = np.asarray(background, dtype=np.uint8)
    if len(pts) == 0:
        return img
    from common.projection import project_points  # (numba: imported on first use)

    K = camera.intrinsics(res) if K is None else np.asarray(K, dtype=np.float64)
    depth, index = project_points(pts[:, :3], K, E[None], res, res, U=1)
    depth, idx = depth[0], index[0]
    if fill_holes:
        depth, idx = fill_see_through(depth, idx)
    z = np.where(idx >= 0, depth.astype(np.float64), np.inf)
    best, bidx = z.copy(), idx.copy()
    for dy, dx in offsets:
        zs = _shift(z, dy, dx, np.inf)
        better = zs < best
        best[better] = zs[better]
        bidx[better] = _shift(idx, dy, dx, -1)[better]
    hit = bidx >= 0
    if not hit.any():
        return img
    col = colors[bidx[hit]]
    if col.dtype == np.uint8 and not shade:
        img[hit] = col
        return img
    col = col / 255.0 if col.dtype == np.uint8 else col.astype(np.float64)
    if shade:
        zh = best[hit]
        lo, hi = zh.min(), zh.max()
        col = col * (1.0 - 0.4 * (zh - lo) / max(hi - lo, 1e-9))[:, None]
    img[hit] = np.clip(np.round(col * 255.0), 0, 255).astype(np.uint8)
    return img
