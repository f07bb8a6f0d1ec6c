"""Depth at the pixel centre: where the pixel-centre ray meets the winning point's tangent
plane (:func:`plane_depth`)."""

from __future__ import annotations

import numpy as np

from common import camera
from common.projection import _numba


if _numba is not None:

    @_numba.njit(cache=True, nogil=True, inline="always")
    def _tangent_z_nb(points, normals, i, E, v, rx, ry, use_plane, max_correction, min_cos):  # pragma: no cover
        """(camera z of point i in view v, z where the ray (rx, ry, 1) meets the point's tangent
        plane, NaN when ``use_plane`` is False, the ray is within arccos(min_cos) of the plane,
        the hit lies behind the camera or further than ``max_correction`` from the point)."""
        p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
        c2 = E[v, 2, 0] * p0 + E[v, 2, 1] * p1 + E[v, 2, 2] * p2 + E[v, 2, 3]
        if not use_plane:
            return c2, np.nan
        q0, q1, q2 = normals[i, 0], normals[i, 1], normals[i, 2]
        # point and normal in camera axes
        c0 = E[v, 0, 0] * p0 + E[v, 0, 1] * p1 + E[v, 0, 2] * p2 + E[v, 0, 3]
        c1 = E[v, 1, 0] * p0 + E[v, 1, 1] * p1 + E[v, 1, 2] * p2 + E[v, 1, 3]
        n0 = E[v, 0, 0] * q0 + E[v, 0, 1] * q1 + E[v, 0, 2] * q2
        n1 = E[v, 1, 0] * q0 + E[v, 1, 1] * q1 + E[v, 1, 2] * q2
        n2 = E[v, 2, 0] * q0 + E[v, 2, 1] * q1 + E[v, 2, 2] * q2
        nd = n0 * rx + n1 * ry + n2
        cos = abs(nd) / np.sqrt(rx * rx + ry * ry + 1.0)
        if cos < min_cos:
            return c2, np.nan
        z = (n0 * c0 + n1 * c1 + n2 * c2) / nd
        if z > 0 and abs(z - c2) <= max_correction:
            return c2, z
        return c2, np.nan

    @_numba.njit(cache=True, nogil=True, parallel=True)
    def _plane_nb(depth, index, points, normals, K, E, max_correction, min_cos, out):  # pragma: no cover
        V, H, W = depth.shape
        for v in _numba.prange(V):  # views are independent
            for y in range(H):
                dy = (y + 0.5 - K[1, 2]) / K[1, 1]
                for x in range(W):
                    out[v, y, x] = depth[v, y, x]
                    i = index[v, y, x]
                    if i < 0:
                        continue
                    dx = (x + 0.5 - K[0, 2] - K[0, 1] * dy) / K[0, 0]
                    _, z = _tangent_z_nb(points, normals, i, E, v, dx, dy, True, max_correction, min_cos)
                    if z == z:
                        out[v, y, x] = np.float32(z)
else:  # pragma: no cover - exercised where numba is absent
    _plane_nb = None


def plane_depth(depth: np.ndarray, index: np.ndarray, points: np.ndarray, normals: np.ndarray, K: np.ndarray,
                extrinsics: np.ndarray, max_correction: float = 0.02, min_cos: float = 0.02,
                backend: str = "auto") -> np.ndarray:
    """Depth where each pixel-centre ray meets its winning point's tangent plane.

    Args:
        depth, index: (V, H, W) from the projection. points, normals: (P, 3) object frame.
        max_correction: pixels whose plane depth differs from the point's depth by more keep
            the point's depth; so do rays within ``arccos(min_cos)`` of the plane.
        backend: "auto" (compiled when numba is available) or "numpy".
    Returns:
        (V, H, W) float32 corrected depth (0 stays 0).
    """
    kernel = _plane_nb if backend == "auto" else None
    if kernel is not None:
        out = np.empty_like(depth, dtype=np.float32)
        kernel(np.ascontiguousarray(depth, np.float32), np.ascontiguousarray(index, np.int64),
               np.ascontiguousarray(points, np.float64), np.ascontiguousarray(normals, np.float64),
               np.asarray(K, np.float64), np.ascontiguousarray(extrinsics, np.float64), float(max_correction),
               float(min_cos), out)
        return out
    out = depth.copy()
    v, y, x = np.nonzero(index >= 0)
    if not len(v):
        return out
    idx = index[v, y, x]
    R = extrinsics[v, :3, :3]
    t = extrinsics[v, :3, 3]
    p = np.einsum("nij,nj->ni", R, points[idx]) + t
    n = np.einsum("nij,nj->ni", R, normals[idx])
    # ray through the pixel centre with camera z = 1
    dx, dy = camera.image_to_plane(K, x + 0.5, y + 0.5)
    d = np.stack([dx, dy, np.ones_like(dx)], axis=1)
    nd = (n * d).sum(1)
    cos = np.abs(nd) / np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (n * p).sum(1) / nd
    ok = (cos >= min_cos) & np.isfinite(z) & (np.abs(z - p[:, 2]) <= max_correction) & (z > 0)
    out[v[ok], y[ok], x[ok]] = z[ok].astype(np.float32)
    return out
