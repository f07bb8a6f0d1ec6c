"""Point projection (the pseudo-renderer of the paper), batched over views.

Each pixel holds a U x U sub-pixel depth buffer; a point lands in sub-pixel
``(floor(U u), floor(U v))`` and its pixel is that sub-pixel's index divided
by U (integer division, so that pixel and sub-pixel never disagree through
floating-point rounding). Every sub-pixel keeps its nearest point (a true
z-test), then U x U min-pooling keeps the nearest point per pixel. With a true
z-test the min over sub-pixel minima is the min over the pixel's points, so the
(U H) x (U W) buffer is never materialised: one scatter-min over a packed
``(depth bits, point index)`` key gives both the depth and the winning index,
ties going to the lowest point index. ``tests/datagen/test_projection.py``
checks it against a materialised-buffer reference.
"""

from __future__ import annotations

import numpy as np

from . import camera

EMPTY_KEY = np.iinfo(np.uint64).max
#: Points closer than this to the camera plane are dropped.
NEAR = 1e-6


def _pixel_keys(points, K, extrinsics, height, width, U):
    """Linear pixel index (over V*H*W) and packed key of every valid (view, point) pair."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (P, 3), got {pts.shape}")
    if pts.shape[0] >= 2**32:
        raise ValueError("at most 2**32 - 1 points per projection")
    E = np.asarray(extrinsics, dtype=np.float64)
    if E.ndim != 3 or E.shape[1:] != (4, 4):
        raise ValueError(f"extrinsics must be (V, 4, 4), got {E.shape}")
    if int(U) != U or U < 1:
        raise ValueError(f"U must be a positive integer, got {U}")
    U = int(U)
    V = E.shape[0]
    # camera-space coordinates in float64: (V, P)
    cam = camera.to_camera(pts.astype(np.float64, copy=False), E)
    z = cam[..., 2]
    valid = z > NEAR
    zs = np.where(valid, z, 1.0)
    y = cam[..., 1] / zs
    u = K[0, 0] * cam[..., 0] / zs + K[0, 1] * y + K[0, 2]
    v = K[1, 1] * y + K[1, 2]
    su = np.floor(U * u)
    sv = np.floor(U * v)
    valid &= (su >= 0) & (su < U * width) & (sv >= 0) & (sv < U * height)
    vi, pi = np.nonzero(valid)
    px = su[vi, pi].astype(np.int64) // U
    py = sv[vi, pi].astype(np.int64) // U
    lin = (vi * height + py) * width + px
    zf = z[vi, pi].astype(np.float32)
    key = (zf.view(np.uint32).astype(np.uint64) << np.uint64(32)) | pi.astype(np.uint64)
    return V, lin, key


def project_points(
    points: np.ndarray,
    K: np.ndarray,
    extrinsics: np.ndarray,
    height: int,
    width: int,
    U: int = 50,
) -> tuple[np.ndarray, np.ndarray]:
    """Project points into V views with the U x U buffer and a true z-test.

    Args:
        points: (P, 3) object-frame positions.
        K: (3, 3) intrinsics. extrinsics: (V, 4, 4) world-to-camera.
        height, width: image size in pixels. U: sub-pixel buffer size per pixel.

    Returns:
        depth: (V, H, W) float32 camera z of the nearest point, 0 where empty.
        index: (V, H, W) int64 index of that point into ``points``, -1 where empty.
    """
    V, lin, key = _pixel_keys(points, K, extrinsics, height, width, U)
    buf = np.full(V * height * width, EMPTY_KEY, dtype=np.uint64)
    np.minimum.at(buf, lin, key)
    filled = buf != EMPTY_KEY
    index = np.full(buf.shape, -1, dtype=np.int64)
    index[filled] = (buf[filled] & np.uint64(0xFFFFFFFF)).astype(np.int64)
    depth = np.zeros(buf.shape, dtype=np.float32)
    depth[filled] = (buf[filled] >> np.uint64(32)).astype(np.uint32).view(np.float32)
    return depth.reshape(V, height, width), index.reshape(V, height, width)


def gather(index: np.ndarray, values: np.ndarray, fill=0) -> np.ndarray:
    """Per-pixel attribute of the winning point: ``values[index]``, ``fill`` where index is -1.

    Args:
        index: (..., ) int64 from :func:`project_points`.
        values: (P, C) or (P,) per-point attribute.
    Returns:
        (..., C) or (...) array of ``values.dtype``.
    """
    values = np.asarray(values)
    out = values[np.where(index >= 0, index, 0)]
    out[index < 0] = fill
    return out
