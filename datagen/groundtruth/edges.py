"""Edge pixels (silhouette, depth steps, disagreement with the RGB alpha) and their decision by
the ray through their centres, the pixel-centre rule (:func:`edge_pixels`, :func:`resolve_edges`),
or, for the fixed views, by supersampled rays, the coverage rule (:func:`cover_edges`)."""

from __future__ import annotations

import numpy as np

from common import camera
from .filters import _NEIGHBOURS, _shifted
from common.projection import _numba


def _edge_pixels_numpy(depth, tolerance, hint, hint_views):
    filled = depth > 0
    edge = np.zeros_like(filled)
    edge[hint_views] = hint[hint_views] != filled[hint_views]
    for dy, dx in _NEIGHBOURS:
        nd = _shifted(depth, dy, dx, 0)
        nf = nd > 0
        edge |= nf != filled
        edge |= filled & nf & (np.abs(nd - depth) > tolerance)
    return edge


def _resolve_numpy(index, v, y, x, z_ray, hit, points, normals, K, E, tolerance, max_correction, min_cos):
    """Plain numpy version of :func:`_resolve_nb`: (new index, per-pixel flags) of the listed pixels."""
    V, H, W = index.shape
    offs = [(0, 0)] + _NEIGHBOURS
    cand = np.full((len(v), len(offs)), -1, np.int64)
    for k, (dy, dx) in enumerate(offs):
        yy, xx = y + dy, x + dx
        ok = (yy >= 0) & (yy < H) & (xx >= 0) & (xx < W)
        cand[ok, k] = index[v[ok], yy[ok], xx[ok]]
    has = cand >= 0
    ci = np.where(has, cand, 0)
    R, t = E[v, :3, :3], E[v, :3, 3]
    c = np.einsum("nij,nkj->nki", R, points[ci]) + t[:, None]  # (n, 9, 3) camera axes
    z_c = c[..., 2]
    if normals is not None:
        n = np.einsum("nij,nkj->nki", R, normals[ci])
        rx, ry = camera.image_to_plane(K, x + 0.5, y + 0.5)
        d = np.stack([rx, ry, np.ones_like(rx)], axis=1)[:, None]  # the centre ray with camera z = 1
        nd = (n * d).sum(-1)
        cos = np.abs(nd) / np.linalg.norm(d, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            zp = (n * c).sum(-1) / nd
        ok = (cos >= min_cos) & np.isfinite(zp) & (zp > 0) & (np.abs(zp - z_c) <= max_correction)
        z_c = np.where(ok, zp, z_c)
    err = np.where(has, np.abs(z_c - z_ray[:, None]), np.inf)
    best = np.argmin(err, axis=1)  # first of equal errors, as the compiled loop
    rows = np.arange(len(v))
    own_ok = err[:, 0] <= tolerance
    pick = np.where(own_ok, 0, best)
    new_index = np.where(hit, cand[rows, pick], -1)
    # flags: 1 cleared (a point there, no hit), 2 repointed, 4 unmatched (a hit, no candidate within tolerance)
    flags = np.where(~hit & (cand[:, 0] >= 0), 1, 0) + np.where(hit & ~own_ok & has.any(1), 2, 0) \
        + np.where(hit & ~(err[rows, best] <= tolerance), 4, 0)
    return new_index, flags


if _numba is not None:
    from .filters import _DX, _DY
    from .planes import _tangent_z_nb

    @_numba.njit(cache=True, nogil=True, parallel=True)
    def _edge_nb(depth, tolerance, hint, hint_views, edge):  # pragma: no cover - compiled
        V, H, W = depth.shape
        for v in _numba.prange(V):
            for y in range(H):
                for x in range(W):
                    d0 = depth[v, y, x]
                    f0 = d0 > 0
                    e = hint_views[v] and (hint[v, y, x] != f0)
                    k = 0
                    while k < 8 and not e:
                        yy = y + _DY[k]
                        xx = x + _DX[k]
                        dn = depth[v, yy, xx] if (0 <= yy < H and 0 <= xx < W) else np.float32(0)
                        fn = dn > 0
                        if fn != f0 or (f0 and abs(dn - d0) > tolerance):
                            e = True
                        k += 1
                    edge[v, y, x] = e

    @_numba.njit(cache=True, nogil=True, parallel=True)
    def _resolve_nb(index, v, y, x, z_ray, hit, points, normals, use_normals, K, E, tolerance, max_correction,
                    min_cos, new_index, flags):  # pragma: no cover - compiled
        V, H, W = index.shape
        for j in _numba.prange(len(v)):
            vv, py, px = v[j], y[j], x[j]
            ry = (py + 0.5 - K[1, 2]) / K[1, 1]
            rx = (px + 0.5 - K[0, 2] - K[0, 1] * ry) / K[0, 0]
            own = index[vv, py, px]
            best_i = -1
            best_e = np.inf
            own_e = np.inf
            any_c = False
            for k in range(9):
                if k == 0:
                    yy, xx = py, px
                else:
                    yy = py + _DY[k - 1]
                    xx = px + _DX[k - 1]
                    if yy < 0 or yy >= H or xx < 0 or xx >= W:
                        continue
                i = index[vv, yy, xx]
                if i < 0:
                    continue
                any_c = True
                c2, zp = _tangent_z_nb(points, normals, i, E, vv, rx, ry, use_normals, max_correction, min_cos)
                zc = zp if zp == zp else c2
                e = abs(zc - z_ray[j])
                if k == 0:
                    own_e = e
                if e < best_e:
                    best_e = e
                    best_i = i
            f = 0
            if not hit[j]:
                new_index[j] = -1
                if own >= 0:
                    f += 1
            else:
                if own >= 0 and own_e <= tolerance:
                    new_index[j] = own
                else:
                    new_index[j] = best_i
                    if any_c:
                        f += 2
                if not best_e <= tolerance:
                    f += 4
            flags[j] = f
else:  # pragma: no cover - exercised where numba is absent
    _edge_nb = _resolve_nb = None


def edge_pixels(depth: np.ndarray, tolerance: float, hint_mask: np.ndarray | None = None,
                hint_views=None, backend: str = "auto") -> np.ndarray:
    """Pixels where a point projection cannot tell what the pixel centre sees.

    A pixel is an edge pixel when its 8-neighbourhood holds both object and empty pixels
    (the silhouette: a point anywhere in the footprint marks a pixel whose centre may be
    uncovered, and a gap between points leaves one whose centre is covered), or a neighbour
    whose depth differs by more than ``tolerance`` (a depth discontinuity, where the winner
    may lie on the near surface while the centre sees the far one, or see-through).
    Image borders count as empty. ``hint_mask`` (V, H, W) bool is another estimate of the
    silhouette (the RGB alpha) for the views ``hint_views`` (a (V,) bool, default all):
    where it and the projection disagree, the pixel is an edge pixel too.
    ``backend``: "auto" (compiled when numba is available) or "numpy"; both give the same.
    """
    depth = np.ascontiguousarray(depth, np.float32)
    V = len(depth)
    hint = np.zeros(depth.shape, bool) if hint_mask is None else np.ascontiguousarray(hint_mask, bool)
    views = np.zeros(V, bool) if hint_mask is None else (
        np.ones(V, bool) if hint_views is None else np.asarray(hint_views, bool))
    if backend == "auto" and _edge_nb is not None:
        edge = np.empty(depth.shape, bool)
        _edge_nb(depth, np.float32(tolerance), hint, views, edge)
        return edge
    return _edge_pixels_numpy(depth, np.float32(tolerance), hint, views)


def _choose(index, v, y, x, z_ray, hit, points, normals, K, extrinsics, tolerance, max_correction, min_cos,
            backend="auto"):
    """(new index, flags) of the listed pixels whose surface is at ``z_ray`` where ``hit``: the
    candidate among the pixel's own and its 8 neighbours' winners of ``index`` (:func:`resolve_edges`)."""
    pts = np.ascontiguousarray(points, np.float64)
    nrm = None if normals is None else np.ascontiguousarray(normals, np.float64)
    K = np.asarray(K, np.float64)
    E = np.ascontiguousarray(extrinsics, np.float64)
    if backend == "auto" and _resolve_nb is not None:
        new_index = np.empty(len(v), np.int64)
        flags = np.empty(len(v), np.int64)
        _resolve_nb(index, v, y, x, z_ray, hit, pts, pts if nrm is None else nrm, nrm is not None, K, E,
                    float(tolerance), float(max_correction), float(min_cos), new_index, flags)
        return new_index, flags
    return _resolve_numpy(index, v, y, x, z_ray, hit, pts, nrm, K, E, tolerance, max_correction, min_cos)


def resolve_edges(depth: np.ndarray, index: np.ndarray, edge: np.ndarray, cast, points: np.ndarray,
                  normals: np.ndarray | None, K: np.ndarray, extrinsics: np.ndarray, tolerance: float,
                  max_correction: float = 0.02, min_cos: float = 0.02, backend: str = "auto"
                  ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Decide the edge pixels by the exact ray through their centres (the pixel-centre rule).

    ``cast(views, rows, cols) -> (z, hit)`` is the ray cast (camera z of the first hit). An
    edge pixel whose centre ray misses becomes empty. One whose ray hits takes the ray's depth
    and, as its point (texture, and the surface its coordinates come from), the candidate
    among its own winner and its 8 neighbours' winners whose surface lies closest to the hit
    along the ray (each candidate's depth at this pixel centre on its tangent plane when
    ``normals`` are given, bounded by ``max_correction``); its own winner is kept when it lies
    within ``tolerance``.

    Returns:
        depth, index (new arrays) and counts: ``edge_pixels``, ``cleared`` (a point there, the
        ray misses), ``repointed`` (another point chosen), ``unmatched`` (hits with no candidate
        within ``tolerance``: the depth is the ray's, the texture the nearest candidate's).
    """
    depth = depth.copy()
    index = np.ascontiguousarray(index, np.int64).copy()
    v, y, x = np.nonzero(edge)
    stats = {"edge_pixels": int(len(v)), "cleared": 0, "repointed": 0, "unmatched": 0}
    if not len(v):
        return depth, index, stats
    z_ray, hit = cast(v, y, x)
    z_ray = np.asarray(z_ray, np.float64)
    hit = np.asarray(hit, bool)
    new_index, flags = _choose(index, v, y, x, z_ray, hit, points, normals, K, extrinsics, tolerance,
                               max_correction, min_cos, backend)
    depth[v, y, x] = np.where(hit, z_ray, 0).astype(np.float32)
    index[v, y, x] = new_index
    stats["cleared"] = int(((flags & 1) > 0).sum())
    stats["repointed"] = int(((flags & 2) > 0).sum())
    stats["unmatched"] = int(((flags & 4) > 0).sum())
    return depth, index, stats


def subpixel_offsets(n: int) -> np.ndarray:
    """(n * n, 2) (x, y) points of an n x n grid over a pixel, at the centres of its cells."""
    c = (np.arange(n) + 0.5) / n
    x, y = np.meshgrid(c, c)
    return np.stack([x.ravel(), y.ravel()], axis=1)


def cover_edges(depth: np.ndarray, index: np.ndarray, before: np.ndarray, pixels: np.ndarray, cast,
                points: np.ndarray, normals: np.ndarray | None, K: np.ndarray, extrinsics: np.ndarray,
                rays: int, tolerance: float, max_correction: float = 0.02, min_cos: float = 0.02,
                backend: str = "auto") -> tuple[np.ndarray, np.ndarray, dict]:
    """The coverage rule for the edge pixels whose centre ray misses: object when any of
    ``rays`` x ``rays`` rays through the pixel (:func:`subpixel_offsets`) hits.

    ``pixels`` (V, H, W) bool: the pixels to decide (edge pixels of the coverage views that
    :func:`resolve_edges` left empty). ``cast(views, rows, cols, offsets) -> (z, hit)`` casts
    through the points ``offsets`` (N, 2) of the listed pixels. A covered pixel takes the depth
    of its hitting ray nearest the pixel centre (the first such ray of equal distance), and as
    its point the candidate among its own and its 8 neighbours' winners of the projection
    (``before``, the index before the edge decisions) whose surface lies nearest that depth, as
    :func:`resolve_edges` chooses. So a part thinner than a pixel keeps every pixel it touches.

    Returns:
        depth, index (new arrays) and counts: ``covered`` (pixels made object), ``uncovered``.
    """
    depth = depth.copy()
    index = index.copy()
    v, y, x = np.nonzero(pixels)
    stats = {"covered": 0, "uncovered": 0}
    if not len(v):
        return depth, index, stats
    offs = subpixel_offsets(rays)
    m = len(offs)
    z, hit = cast(np.repeat(v, m), np.repeat(y, m), np.repeat(x, m), np.tile(offs, (len(v), 1)))
    z = np.asarray(z, np.float64).reshape(len(v), m)
    hit = np.asarray(hit, bool).reshape(len(v), m)
    covered = hit.any(axis=1)
    near = np.where(hit, ((offs - 0.5) ** 2).sum(1)[None], np.inf)
    z_sub = np.where(covered, z[np.arange(len(v)), np.argmin(near, axis=1)], 0.0)
    new_index, _ = _choose(np.ascontiguousarray(before, np.int64), v, y, x, z_sub, covered, points, normals, K,
                           extrinsics, tolerance, max_correction, min_cos, backend)
    depth[v, y, x] = z_sub.astype(np.float32)
    index[v, y, x] = new_index
    stats["covered"] = int(covered.sum())
    stats["uncovered"] = int((~covered).sum())
    return depth, index, stats
