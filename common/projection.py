"""Point projection (the pseudo-renderer of the paper), batched over views.

Each pixel holds a U x U sub-pixel depth buffer; a point lands in sub-pixel
``(floor(U u), floor(U v))`` and its pixel is that sub-pixel's index divided
by U (integer division, so that pixel and sub-pixel never disagree through
floating-point rounding). Every sub-pixel keeps its nearest point (a true
z-test), then U x U min-pooling keeps the nearest point per pixel. With a true
z-test the min over sub-pixel minima is the min over the pixel's points, so the
(U H) x (U W) buffer is never materialised: one scatter-min over a packed
``(float32 depth bits << 32 | point index)`` key gives both the depth and the
winning index, ties going to the lowest point index (positive float32 bit
patterns order like the numbers). ``tests/datagen/test_projection.py`` checks
it against a materialised-buffer reference.

Two implementations give the same result: a compiled loop (numba, used when
it is importable) and plain numpy (``backend="numpy"``); a test proves them
equal.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

EMPTY_KEY = np.iinfo(np.uint64).max
#: Points closer than this to the camera plane are dropped.
NEAR = 1e-6

try:  # optional compiled fast path
    import numba as _numba
except Exception:  # pragma: no cover - exercised where numba is absent
    _numba = None

if _numba is not None:
    # Module-level functions, so that numba's on-disk cache is found again by the next
    # process (a kernel defined inside a function closes over its callees, which makes
    # every process miss the cache, recompile for about 2 s and add another cache entry).

    @_numba.njit(cache=True, nogil=True, inline="always")
    def _locate_nb(pts, i, E, v, K, H, W, U):  # pragma: no cover - compiled
        """(pixel column or -1, pixel row, camera z, u, v) of point i in view v.

        The pixel is the sub-pixel index divided by U. The sub-pixel index ``s`` is an
        integer-valued float below 2**53 and ``s / U`` is at least 1 / U away from the
        next integer unless it is one, so ``floor(s / U)`` in floating point is exactly
        the integer division (and cheaper than an int64 division).
        """
        px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
        z = E[v, 2, 0] * px + E[v, 2, 1] * py + E[v, 2, 2] * pz + E[v, 2, 3]
        if not z > NEAR:
            return -1, 0, z, 0.0, 0.0
        x = E[v, 0, 0] * px + E[v, 0, 1] * py + E[v, 0, 2] * pz + E[v, 0, 3]
        y = E[v, 1, 0] * px + E[v, 1, 1] * py + E[v, 1, 2] * pz + E[v, 1, 3]
        yn = y / z
        u = K[0, 0] * x / z + K[0, 1] * yn + K[0, 2]
        w = K[1, 1] * yn + K[1, 2]
        su = np.floor(U * u)
        sv = np.floor(U * w)
        if su < 0 or su >= U * W or sv < 0 or sv >= U * H:
            return -1, 0, z, u, w
        return np.int64(su / U), np.int64(sv / U), z, u, w

    @_numba.njit(cache=True, nogil=True, parallel=True)
    def _scatter_nb(pts, E, K, H, W, U, buf):  # pragma: no cover - compiled
        for v in _numba.prange(E.shape[0]):  # views write disjoint parts of buf
            base = v * H * W
            for i in range(pts.shape[0]):
                qx, qy, z, _, _ = _locate_nb(pts, i, E, v, K, H, W, U)
                if qx < 0:
                    continue
                lin = base + qy * W + qx
                key = (np.uint64(np.float32(z).view(np.uint32)) << np.uint64(32)) | np.uint64(i)
                if key < buf[lin]:
                    buf[lin] = key

    @_numba.njit(cache=True, nogil=True, error_model="numpy")
    def _camera_tile_nb(cx, cy, cz, s0, m, E, v, K, U, tz, tu, tw, tsu, tsv):  # pragma: no cover - compiled
        """:func:`_locate_nb`'s arithmetic for points ``s0 .. s0 + m`` (coordinate columns
        ``cx``, ``cy``, ``cz``) in view ``v``, without its branches, so that the loop runs in
        SIMD lanes: camera z, u, w and the sub-pixel indices floor(U u), floor(U w). Where
        z <= NEAR the values are meaningless (a division by z); the caller skips them, as
        :func:`_locate_nb` does (the numpy error model only lets those divisions through)."""
        e00, e01, e02, e03 = E[v, 0, 0], E[v, 0, 1], E[v, 0, 2], E[v, 0, 3]
        e10, e11, e12, e13 = E[v, 1, 0], E[v, 1, 1], E[v, 1, 2], E[v, 1, 3]
        e20, e21, e22, e23 = E[v, 2, 0], E[v, 2, 1], E[v, 2, 2], E[v, 2, 3]
        k00, k01, k02, k11, k12 = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
        for j in range(m):
            px, py, pz = cx[s0 + j], cy[s0 + j], cz[s0 + j]
            z = e20 * px + e21 * py + e22 * pz + e23
            x = e00 * px + e01 * py + e02 * pz + e03
            y = e10 * px + e11 * py + e12 * pz + e13
            yn = y / z
            u = k00 * x / z + k01 * yn + k02
            w = k11 * yn + k12
            tz[j] = z
            tu[j] = u
            tw[j] = w
            tsu[j] = np.floor(U * u)
            tsv[j] = np.floor(U * w)

    @_numba.njit(cache=True, nogil=True, error_model="numpy")
    def _centred_view_nb(cx, cy, cz, E, v, K, H, W, U, tol, buf, zout, zb, pix, zs, d2s, tile):  # pragma: no cover
        """Both passes of :func:`project_points_centred` for view ``v``.

        Pass 1 locates every point once (:func:`_camera_tile_nb` by tiles, then
        :func:`_locate_nb`'s tests and pixel), fills the view's z-buffer ``zb`` (float32
        nearest depth, +inf where empty) and keeps each point's pixel, float32 depth and
        squared distance to the pixel centre (in ``pix``, ``zs``, ``d2s``: scratch of P
        entries, reused from view to view; ``tile``: (5, B) scratch); pass 2 reads them back.
        """
        HW = H * W
        P = cx.shape[0]
        zb[:] = np.inf
        base = v * HW
        B = tile.shape[1]
        tz, tu, tw, tsu, tsv = tile[0], tile[1], tile[2], tile[3], tile[4]
        UW, UH = U * W, U * H
        for s0 in range(0, P, B):
            m = min(B, P - s0)
            _camera_tile_nb(cx, cy, cz, s0, m, E, v, K, U, tz, tu, tw, tsu, tsv)
            for j in range(m):
                i = s0 + j
                z, su, sv = tz[j], tsu[j], tsv[j]
                if not z > NEAR or su < 0 or su >= UW or sv < 0 or sv >= UH:
                    pix[i] = -1
                    continue
                qx, qy = np.int64(su / U), np.int64(sv / U)  # the integer division (see _locate_nb)
                r = qy * W + qx
                zf = np.float32(z)
                pix[i] = r
                zs[i] = zf
                du = tu[j] - (qx + 0.5)
                dv = tw[j] - (qy + 0.5)
                d2s[i] = np.float32(du * du + dv * dv)
                if zf < zb[r]:
                    zb[r] = zf
        for i in range(P):
            r = pix[i]
            if r < 0:
                continue
            if zs[i] > zb[r] + tol:
                continue
            key = (np.uint64(np.float32(d2s[i]).view(np.uint32)) << np.uint64(32)) | np.uint64(i)
            if key < buf[base + r]:
                buf[base + r] = key
                zout[base + r] = zs[i]

    @_numba.njit(cache=True, nogil=True, parallel=True)
    def _centred_nb(pts, E, K, H, W, U, tol, buf, zout, threads):  # pragma: no cover - compiled
        """:func:`_centred_view_nb` for every view, the views dealt to ``threads`` threads, each
        with its own scratch; gives what :func:`project_points` followed by
        :func:`_centre_numpy` gives (tested)."""
        V, P = E.shape[0], pts.shape[0]
        cx = np.ascontiguousarray(pts[:, 0])
        cy = np.ascontiguousarray(pts[:, 1])
        cz = np.ascontiguousarray(pts[:, 2])
        T = max(min(threads, V), 1)
        for t in _numba.prange(T):  # views write disjoint parts of buf
            zb = np.empty(H * W, np.float32)
            pix = np.empty(P, np.int32)
            zs = np.empty(P, np.float32)
            d2s = np.empty(P, np.float32)
            tile = np.empty((5, 512))
            for v in range(t, V, T):
                _centred_view_nb(cx, cy, cz, E, v, K, H, W, U, tol, buf, zout, zb, pix, zs, d2s, tile)
else:  # pragma: no cover - exercised where numba is absent
    _scatter_nb = _centred_nb = None


def _locate_numpy(pts, E, v, K, H, W, U):
    """Plain numpy :func:`_locate_nb` of every point in view ``v``: (valid, column, row, z, u, w)."""
    cam = pts @ E[v, :3, :3].T + E[v, :3, 3]
    z = cam[:, 2]
    valid = z > NEAR
    zs = np.where(valid, z, 1.0)
    yn = cam[:, 1] / zs
    u = K[0, 0] * cam[:, 0] / zs + K[0, 1] * yn + K[0, 2]
    w = K[1, 1] * yn + K[1, 2]
    su = np.floor(U * u)
    sv = np.floor(U * w)
    valid &= (su >= 0) & (su < U * W) & (sv >= 0) & (sv < U * H)
    qx = np.where(valid, su, 0).astype(np.int64) // U
    qy = np.where(valid, sv, 0).astype(np.int64) // U
    return valid, qx, qy, z, u, w


def _centre_numpy(pts, E, K, H, W, U, zmin, tol, buf):
    V, P = len(E), len(pts)
    idx = np.arange(P, dtype=np.uint64)
    dump = V * H * W
    for v in range(V):
        valid, qx, qy, z, u, w = _locate_numpy(pts, E, v, K, H, W, U)
        lin = (v * H + qy) * W + qx
        valid &= ~(z.astype(np.float32) > zmin[np.where(valid, lin, 0)] + np.float32(tol))
        d2 = ((u - (qx + 0.5)) ** 2 + (w - (qy + 0.5)) ** 2).astype(np.float32)
        key = (d2.view(np.uint32).astype(np.uint64) << np.uint64(32)) | idx
        np.minimum.at(buf, np.where(valid, lin, dump), key)


def project_points_centred(points: np.ndarray, K: np.ndarray, extrinsics: np.ndarray, height: int, width: int,
                           U: int = 50, front_tolerance: float = 0.01, backend: str = "auto"):
    """Like :func:`project_points`, but each pixel's winner is the front-surface point nearest its centre.

    Pass 1 finds the nearest depth per pixel (the U x U z-buffer). Pass 2 considers only
    the points of the pixel within ``front_tolerance`` (object units) of that depth, i.e.
    on the visible surface, and keeps the one whose projection lies closest to the pixel
    centre. On surfaces seen at grazing angles a pixel's footprint spans a long stretch of
    depth; the plain nearest point sits at the footprint's near edge while a ray through
    the centre meets the surface further away. Ties go to the lowest point index.

    Returns:
        depth (V, H, W) float32 of the chosen points (0 where empty), index (V, H, W) int64.
    """
    pts, E, U = _check(points, extrinsics, U)
    K = np.asarray(K, dtype=np.float64)
    V = len(E)
    buf = np.full(V * height * width + 1, EMPTY_KEY, dtype=np.uint64)
    compiled = backend in ("auto", "numba") and _centred_nb is not None and len(pts)
    if backend == "numba" and _centred_nb is None:
        raise RuntimeError("numba is not importable; use backend='numpy'")
    if compiled:  # both passes in one kernel, which also writes the winner's camera z
        zout = np.zeros(V * height * width + 1, np.float32)
        _centred_nb(pts, E, K, int(height), int(width), U, np.float32(front_tolerance), buf, zout,
                    _numba.get_num_threads())
    elif len(pts):
        zmin, _ = project_points(pts, K, E, height, width, U, backend)
        zbuf = np.where(zmin > 0, zmin, np.inf).astype(np.float32).ravel()
        zbuf = np.concatenate([zbuf, np.full(1, np.inf, np.float32)])
        _centre_numpy(pts, E, K, int(height), int(width), U, zbuf, front_tolerance, buf)
    buf = buf[:-1]
    filled = buf != EMPTY_KEY
    index = np.where(filled, (buf & np.uint64(0xFFFFFFFF)).astype(np.int64), -1)
    if compiled:
        cam_z = zout[:-1]
    else:
        cam_z = np.zeros(index.size, np.float32)
        vv = np.repeat(np.arange(V), height * width)[filled]
        ii = index[filled]
        cam_z[filled] = (np.einsum("nj,nj->n", E[vv, 2, :3], pts[ii]) + E[vv, 2, 3]).astype(np.float32)
    return cam_z.reshape(V, height, width), index.reshape(V, height, width)


def _check(points, extrinsics, U):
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
    return np.ascontiguousarray(pts, dtype=np.float64), np.ascontiguousarray(E), int(U)


def _scatter_numpy(pts, E, K, H, W, U, buf):
    """Plain numpy version of the kernel: one view at a time, invalid points sent to a dump slot."""
    V, P = len(E), len(pts)
    idx = np.arange(P, dtype=np.uint64)
    dump = V * H * W
    for v in range(V):
        valid, qx, qy, z, _, _ = _locate_numpy(pts, E, v, K, H, W, U)
        lin = np.where(valid, (v * H + qy) * W + qx, dump)
        key = (z.astype(np.float32).view(np.uint32).astype(np.uint64) << np.uint64(32)) | idx
        np.minimum.at(buf, lin, key)


def project_points(
    points: np.ndarray,
    K: np.ndarray,
    extrinsics: np.ndarray,
    height: int,
    width: int,
    U: int = 50,
    backend: str = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Project points into V views with the U x U buffer and a true z-test.

    Args:
        points: (P, 3) object-frame positions.
        K: (3, 3) intrinsics. extrinsics: (V, 4, 4) world-to-camera.
        height, width: image size in pixels. U: sub-pixel buffer size per pixel.
        backend: "auto" (compiled when available), "numba" or "numpy".

    Returns:
        depth: (V, H, W) float32 camera z of the nearest point, 0 where empty.
        index: (V, H, W) int64 index of that point into ``points``, -1 where empty.
    """
    pts, E, U = _check(points, extrinsics, U)
    K = np.asarray(K, dtype=np.float64)
    V = len(E)
    buf = np.full(V * height * width + 1, EMPTY_KEY, dtype=np.uint64)
    kernel = _scatter_nb if backend in ("auto", "numba") else None
    if backend == "numba" and kernel is None:
        raise RuntimeError("numba is not importable; use backend='numpy'")
    if kernel is not None and len(pts):
        kernel(pts, E, K, int(height), int(width), U, buf)
    elif len(pts):
        _scatter_numpy(pts, E, K, int(height), int(width), U, buf)
    buf = buf[:-1]
    filled = buf != EMPTY_KEY
    index = np.where(filled, (buf & np.uint64(0xFFFFFFFF)).astype(np.int64), -1)
    depth = np.where(filled, (buf >> np.uint64(32)).astype(np.uint32), 0).view(np.float32)
    return depth.reshape(V, height, width), index.reshape(V, height, width)


def gather(index: np.ndarray, values: np.ndarray, fill=0) -> np.ndarray:
    """Per-pixel attribute of the winning point: ``values[index]``, ``fill`` where index is -1.

    Args:
        index: (...) int64 from :func:`project_points`.
        values: (P, C) or (P,) per-point attribute.
    Returns:
        (..., C) or (...) array of ``values.dtype``.
    """
    values = np.asarray(values)
    # index -1 picks the appended fill row (np.take is several times faster than fancy indexing)
    ext = np.concatenate([values, np.full((1,) + values.shape[1:], fill, values.dtype)])
    return np.take(ext, index, axis=0)
