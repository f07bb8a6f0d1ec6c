"""Ground-truth maps by point projection, and their agreement with a ray cast.

The paper renders ground-truth depth and texture views by projecting 100,000
sampled points with a 50 x 50 sub-pixel buffer. Points are infinitely small, so
where fewer than about one point falls in a pixel the back of the object shows
through the front (docs/DESIGN.md, "see-through"). The default method here
stays a point projection but fixes that in two ways, both measured against
Mitsuba ray casts (``agreement``):

1. Density: the maps are projected from a denser sample than the stored
   ``points`` (``density`` points per pixel footprint at the camera distance,
   from the mesh's surface area), seeded from the model's seed.
2. A see-through filter: a pixel whose depth lies behind at least ``votes`` of
   its 8 neighbours by more than ``tolerance`` (a speck of back surface seen
   through a gap between front points), or an empty pixel with at least
   ``votes`` filled neighbours (a hole), takes the point of its neighbour of
   median depth. Pixels at real depth edges have far fewer such neighbours and
   are left alone.

3. Depth at the pixel centre: the winning point is a sample somewhere in the
   pixel's footprint, so at grazing angles its depth can differ from the
   surface's depth at the pixel centre (what a ray cast measures) by more
   than the tolerance. With ``plane_correction`` the point carries its
   surface normal and the depth is taken where the pixel-centre ray meets the
   point's tangent plane (a surfel), the change bounded by ``max_correction``.

``method="paper"`` is the plain recipe (the stored points, U = 50, no filter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import camera
from .projection import _numba, gather, project_points, project_points_centred

#: 8-neighbourhood offsets (dy, dx).
_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass
class GTConfig:
    """How ground-truth maps are made.

    Attributes:
        method: "dense" (denser projection sample + see-through filter, the default),
            "paper" (the stored points only, no filter) or "raycast" (exact Mitsuba
            ray casts through pixel centres; texture still from the projected points).
        U: sub-pixel buffer size per pixel.
        density: projected points per pixel footprint (at depth 2) of surface area ("dense").
        min_points / max_points: bounds on the projection sample size ("dense").
        filter: apply the see-through filter ("dense").
        tolerance: depth margin (object units) for the see-through test.
        votes: neighbours (of 8) that must agree before a pixel is replaced or filled.
        iterations: filter passes.
        plane_correction: take the depth where the pixel-centre ray meets the winning
            point's tangent plane ("dense").
        max_correction: largest depth change (object units) the plane correction may make.
        centre_tolerance: when set, each pixel keeps the visible-surface point (within this
            depth of the nearest) closest to the pixel centre, not the nearest point
            (:func:`datagen.projection.project_points_centred`); None for the nearest point.
        edge_rays: decide the edge pixels (silhouette, depth steps over ``edge_tolerance``,
            disagreement with the RGB alpha) by the ray through their centres ("dense";
            :func:`resolve_edges`).
        edge_tolerance: depth step (object units) that makes a pixel an edge pixel.
    """

    method: str = "dense"
    U: int = 50
    density: float = 4.0
    min_points: int = 100_000
    max_points: int = 2_000_000
    filter: bool = False
    tolerance: float = 0.01
    votes: int = 7
    iterations: int = 2
    plane_correction: bool = True
    max_correction: float = 0.02
    centre_tolerance: float | None = 0.01
    edge_rays: bool = True
    edge_tolerance: float = 0.02

    def __post_init__(self):
        if self.method not in ("dense", "paper", "raycast"):
            raise ValueError(f"unknown ground-truth method {self.method!r} (dense, paper, raycast)")


def surface_area(mesh) -> float:
    """Total triangle area of a Mesh (object units squared)."""
    total = 0.0
    for p in mesh.parts:
        tri = p.vertices[p.faces]
        total += 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    return float(total)


def projection_sample_size(area: float, width: int, cfg: GTConfig) -> int:
    """Number of points for the dense projection sample of a surface of ``area`` at ``width`` pixels."""
    footprint = (camera.CAMERA_DISTANCE / (camera.FOCAL_FACTOR * width)) ** 2
    n = int(np.ceil(cfg.density * area / footprint))
    return int(np.clip(n, cfg.min_points, cfg.max_points))


def _shifted(a: np.ndarray, dy: int, dx: int, fill) -> np.ndarray:
    """``a`` (V, H, W) shifted so that out[v, y, x] = a[v, y + dy, x + dx] (``fill`` outside)."""
    out = np.full_like(a, fill)
    H, W = a.shape[1:]
    ys, yd = (slice(dy, H), slice(0, H - dy)) if dy >= 0 else (slice(0, H + dy), slice(-dy, H))
    xs, xd = (slice(dx, W), slice(0, W - dx)) if dx >= 0 else (slice(0, W + dx), slice(-dx, W))
    out[:, yd, xd] = a[:, ys, xs]
    return out


def _filter_pass_numpy(depth, index, tolerance, votes):
    """One filter pass in plain numpy; returns (depth, index, n_changed)."""
    nd = np.stack([_shifted(depth, dy, dx, 0) for dy, dx in _NEIGHBOURS], axis=1)  # (V, 8, H, W)
    ni = np.stack([_shifted(index, dy, dx, -1) for dy, dx in _NEIGHBOURS], axis=1)
    valid = nd > 0
    closer = valid & (nd < depth[:, None] - tolerance)
    speck = (depth > 0) & (closer.sum(1) >= votes)
    hole = (depth == 0) & (valid.sum(1) >= votes)
    fix = speck | hole
    n_fix = int(fix.sum())
    if n_fix:
        v, y, x = np.nonzero(fix)
        cand = np.where(valid[v, :, y, x], nd[v, :, y, x], np.inf)  # (n, 8)
        order = np.argsort(cand, axis=1, kind="stable")
        n_valid = np.isfinite(cand).sum(1)
        pick = order[np.arange(len(v)), (n_valid - 1) // 2]
        depth[v, y, x] = nd[v, pick, y, x]
        index[v, y, x] = ni[v, pick, y, x]
    return depth, index, n_fix


# The compiled kernels are module-level functions so that numba's disk cache is
# found again by the next process (see datagen/projection.py).
if _numba is not None:
    _DY = np.array([d[0] for d in _NEIGHBOURS], np.int64)
    _DX = np.array([d[1] for d in _NEIGHBOURS], np.int64)

    @_numba.njit(cache=True, nogil=True, parallel=True)
    def _filter_nb(depth, index, tolerance, votes, out_d, out_i):  # pragma: no cover - compiled
        V, H, W = depth.shape
        fixed = np.zeros(V, np.int64)
        for v in _numba.prange(V):  # views are independent
            cd = np.empty(8, np.float32)
            ci = np.empty(8, np.int64)
            n_fix = 0
            for y in range(H):
                for x in range(W):
                    d0 = depth[v, y, x]
                    out_d[v, y, x] = d0
                    out_i[v, y, x] = index[v, y, x]
                    n_valid = 0
                    n_closer = 0
                    for k in range(8):
                        yy = y + _DY[k]
                        xx = x + _DX[k]
                        if yy < 0 or yy >= H or xx < 0 or xx >= W:
                            continue
                        dn = depth[v, yy, xx]
                        if dn > 0:
                            # insertion in ascending depth order (stable: earlier neighbours first)
                            j = n_valid
                            while j > 0 and cd[j - 1] > dn:
                                cd[j] = cd[j - 1]
                                ci[j] = ci[j - 1]
                                j -= 1
                            cd[j] = dn
                            ci[j] = index[v, yy, xx]
                            n_valid += 1
                            if dn < d0 - tolerance:
                                n_closer += 1
                    if (d0 > 0 and n_closer >= votes) or (d0 == 0 and n_valid >= votes):
                        m = (n_valid - 1) // 2
                        out_d[v, y, x] = cd[m]
                        out_i[v, y, x] = ci[m]
                        n_fix += 1
            fixed[v] = n_fix
        return fixed.sum()
else:  # pragma: no cover - exercised where numba is absent
    _filter_nb = None


def see_through_filter(depth: np.ndarray, index: np.ndarray, tolerance: float = 0.01, votes: int = 7,
                       iterations: int = 2, backend: str = "auto") -> tuple[np.ndarray, np.ndarray, int]:
    """Replace see-through specks and fill holes from the 8-neighbourhood.

    Args:
        depth: (V, H, W) float32 camera z, 0 = empty. index: (V, H, W) int64 winning point, -1 = empty.
        backend: "auto" (compiled when numba is available) or "numpy"; both give the same result.
    Returns:
        new depth, new index (the replaced pixels carry the point of their neighbour of median
        depth, so attributes stay gathered from one point) and the number of pixels changed.
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32).copy()
    index = np.ascontiguousarray(index, dtype=np.int64).copy()
    kernel = _filter_nb if backend == "auto" else None
    changed = 0
    for _ in range(iterations):
        if kernel is not None:
            out_d, out_i = np.empty_like(depth), np.empty_like(index)
            n_fix = int(kernel(depth, index, np.float32(tolerance), int(votes), out_d, out_i))
            depth, index = out_d, out_i
        else:
            depth, index, n_fix = _filter_pass_numpy(depth, index, tolerance, votes)
        changed += n_fix
        if n_fix == 0:
            break
    return depth, index, changed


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
    dy = (y + 0.5 - K[1, 2]) / K[1, 1]
    dx = (x + 0.5 - K[0, 2] - K[0, 1] * dy) / K[0, 0]
    d = np.stack([dx, dy, np.ones_like(dx)], axis=1)
    nd = (n * d).sum(1)
    cos = np.abs(nd) / np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (n * p).sum(1) / nd
    ok = (cos >= min_cos) & np.isfinite(z) & (np.abs(z - p[:, 2]) <= max_correction) & (z > 0)
    out[v[ok], y[ok], x[ok]] = z[ok].astype(np.float32)
    return out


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


def _resolve_numpy(depth, index, v, y, x, z_ray, hit, points, normals, K, E, tolerance, max_correction, min_cos):
    """Plain numpy version of :func:`_resolve_nb`: (new index, per-pixel flags) of the listed pixels."""
    V, H, W = depth.shape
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
        ry = (y + 0.5 - K[1, 2]) / K[1, 1]
        rx = (x + 0.5 - K[0, 2] - K[0, 1] * ry) / K[0, 0]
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
    pts = np.ascontiguousarray(points, np.float64)
    nrm = None if normals is None else np.ascontiguousarray(normals, np.float64)
    K = np.asarray(K, np.float64)
    E = np.ascontiguousarray(extrinsics, np.float64)
    if backend == "auto" and _resolve_nb is not None:
        new_index = np.empty(len(v), np.int64)
        flags = np.empty(len(v), np.int64)
        _resolve_nb(index, v, y, x, z_ray, hit, pts, pts if nrm is None else nrm, nrm is not None, K, E,
                    float(tolerance), float(max_correction), float(min_cos), new_index, flags)
    else:
        new_index, flags = _resolve_numpy(depth, index, v, y, x, z_ray, hit, pts, nrm, K, E, tolerance,
                                          max_correction, min_cos)
    depth[v, y, x] = np.where(hit, z_ray, 0).astype(np.float32)
    index[v, y, x] = new_index
    stats["cleared"] = int(((flags & 1) > 0).sum())
    stats["repointed"] = int(((flags & 2) > 0).sum())
    stats["unmatched"] = int(((flags & 4) > 0).sum())
    return depth, index, stats


def project_maps(points: np.ndarray, colors: np.ndarray, K: np.ndarray, extrinsics: np.ndarray,
                 height: int, width: int, U: int = 50, filter: bool = True, tolerance: float = 0.01,
                 votes: int = 7, iterations: int = 2, normals: np.ndarray | None = None,
                 max_correction: float = 0.02, centre_tolerance: float | None = None,
                 texture_views: int | None = None, cast=None, hint_mask: np.ndarray | None = None,
                 hint_views=None, edge_tolerance: float = 0.02, stats: dict | None = None):
    """Depth, texture and winning index of coloured points in V views.

    Args:
        points: (P, 3) object frame. colors: (P, 3) float in [0, 1].
        normals: (P, 3) unit normals; when given, depth is taken at the pixel centre on the
            winning point's tangent plane (:func:`plane_depth`).
        texture_views: gather the texture of the first ``texture_views`` views only (None: all).
        cast: ``cast(views, rows, cols) -> (z, hit)``, a ray cast through pixel centres; when
            given, the edge pixels (:func:`edge_pixels` with ``edge_tolerance``, ``hint_mask``
            and ``hint_views``) are decided by it (:func:`resolve_edges`).
        stats: a dict that receives the counts of :func:`resolve_edges`.
    Returns:
        depth (V, H, W) float32, texture (V or texture_views, H, W, 3) uint8, index (V, H, W) int64.
    """
    if centre_tolerance is None:
        depth, index = project_points(points, K, extrinsics, height, width, U)
    else:
        depth, index = project_points_centred(points, K, extrinsics, height, width, U, centre_tolerance)
    if filter:
        depth, index, _ = see_through_filter(depth, index, tolerance, votes, iterations)
    if normals is not None:
        depth = plane_depth(depth, index, np.asarray(points, np.float64), np.asarray(normals, np.float64), K,
                            np.asarray(extrinsics, np.float64), max_correction)
    if cast is not None:
        edge = edge_pixels(depth, edge_tolerance, hint_mask, hint_views)
        depth, index, counts = resolve_edges(depth, index, edge, cast, points, normals, K, extrinsics,
                                             edge_tolerance, max_correction)
        if stats is not None:
            stats.update(counts)
    rgb = np.clip(np.round(np.asarray(colors, dtype=np.float32) * 255.0), 0, 255).astype(np.uint8)
    texture = gather(index if texture_views is None else index[:texture_views], rgb)
    return depth, texture, index


def coords_from_depth(depth: np.ndarray, K: np.ndarray, extrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object-coordinate images of depth maps (the paper's method: back-project through pixel centres).

    Args:
        depth: (V, H, W) camera z. extrinsics: (V, 4, 4).
    Returns:
        coord (V, H, W, 3) float32 (0 where empty) and coord_mask (V, H, W) bool.
    """
    V, H, W = depth.shape
    coord = np.zeros((V, H, W, 3), dtype=np.float32)
    pts, pix = camera.depth_to_points(depth, K, extrinsics)
    coord[pix[:, 0], pix[:, 1], pix[:, 2]] = pts
    return coord, depth > 0


def agreement(depth: np.ndarray, ref_depth: np.ndarray, ref_hit: np.ndarray, threshold: float = 0.02) -> dict:
    """How well point-projected depth maps agree with a ray cast, per view and overall.

    Object pixels are the ray cast's hits. A pixel is *off* when the map is empty there or
    differs by more than ``threshold`` (object units). ``extra`` counts map pixels where
    the ray misses (silhouette dilation), as a fraction of object pixels.
    """
    obj = ref_hit.astype(bool)
    off = obj & ((depth <= 0) | (np.abs(depth - ref_depth) > threshold))
    extra = (depth > 0) & ~obj
    flat = (len(obj), int(np.prod(obj.shape[1:])))  # (also for zero views)
    n_obj = obj.reshape(flat).sum(1)
    per_view = off.reshape(flat).sum(1) / np.maximum(n_obj, 1)
    both = obj & (depth > 0)
    return {
        "threshold": float(threshold),
        "off_fraction": float(off.sum() / max(obj.sum(), 1)),
        "off_fraction_per_view": [round(float(f), 6) for f in per_view],
        "extra_fraction": float(extra.sum() / max(obj.sum(), 1)),
        "mean_abs_error": float(np.abs(depth - ref_depth)[both].mean()) if both.any() else float("nan"),
        "object_pixels": int(obj.sum()),
    }
