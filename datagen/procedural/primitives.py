"""Closed triangle primitives in numpy, the building blocks of :mod:`datagen.procedural`.

Every function returns a :class:`Prim`: ``vertices`` (n, 3) float64, ``faces``
(m, 3) int64 and ``uv`` (n, 2) float64 in [0, 1] (OBJ convention, v = 0 at the
bottom of the image). Each primitive is a closed surface with consistent,
outward-facing triangle winding (counter-clockwise seen from outside; the
enclosed signed volume is positive). Seams of the UV layout duplicate
vertices, so a primitive is closed once vertices at the same position are
welded, not by index.

2D profiles are (N, 2) float64 closed polygons (last point not repeated),
star-shaped about their centroid, so that caps can be fan-triangulated.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Prim(NamedTuple):
    """One closed primitive: (n, 3) float64 vertices, (m, 3) int64 faces, (n, 2) float64 uv."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray


#: Default box grid cell size (object units), see :func:`box`.
BOX_CELL = 0.06

# --------------------------------------------------------------------------- helpers


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed enclosed volume of a closed triangle surface (positive for outward winding)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _oriented(v: np.ndarray, f: np.ndarray, uv: np.ndarray) -> Prim:
    """Flip the whole (combinatorially consistent) surface if it faces inward."""
    if signed_volume(v, f) < 0:
        f = f[:, ::-1]
    return Prim(v, np.ascontiguousarray(f, dtype=np.int64), uv)


def rot(axis: str, angle: float) -> np.ndarray:
    """(3, 3) rotation matrix about the x, y or z axis by ``angle`` radians (right-handed)."""
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)
    if axis == "z":
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)
    raise ValueError(f"rot: axis must be 'x', 'y' or 'z', got {axis!r}")


def transform(prim: Prim, R=None, t=(0.0, 0.0, 0.0), pivot=(0.0, 0.0, 0.0)) -> Prim:
    """Rotate ``prim`` by the proper rotation ``R`` about ``pivot``, then translate by ``t``."""
    v = prim.vertices
    p = np.asarray(pivot, dtype=np.float64)
    if R is not None:
        R = np.asarray(R, dtype=np.float64)
        v = (v - p) @ R.T + p
    return Prim(v + np.asarray(t, dtype=np.float64), prim.faces, prim.uv)


def _perp_frame(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to the unit vector ``d`` and to each other."""
    helper = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    return e1, e2


# --------------------------------------------------------------------------- 2D profiles


def circle(n: int = 24, r: float = 1.0, phase: float = 0.0) -> np.ndarray:
    """(n, 2) points on a circle of radius ``r``, counter-clockwise."""
    t = phase + 2 * np.pi * np.arange(n) / n
    return np.stack([r * np.cos(t), r * np.sin(t)], axis=1)


def superellipse(n: int = 32, a: float = 1.0, b: float = 1.0, p: float = 4.0) -> np.ndarray:
    """(n, 2) superellipse |x/a|^p + |y/b|^p = 1 (p=2 ellipse, large p a rounded rectangle)."""
    t = 2 * np.pi * (np.arange(n) + 0.5) / n
    c, s = np.cos(t), np.sin(t)
    e = 2.0 / p
    return np.stack([a * np.sign(c) * np.abs(c) ** e, b * np.sign(s) * np.abs(s) ** e], axis=1)


def place(profile: np.ndarray, center, ex, ey) -> np.ndarray:
    """Map a (N, 2) profile into 3D: ``center + x * ex + y * ey`` -> (N, 3)."""
    p = np.asarray(profile, dtype=np.float64)
    return (
        np.asarray(center, dtype=np.float64)
        + p[:, :1] * np.asarray(ex, dtype=np.float64)
        + p[:, 1:2] * np.asarray(ey, dtype=np.float64)
    )


_AXES = {
    # sweep axis -> (profile x axis, profile y axis, sweep axis) as unit vectors
    "x": (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])),
    "y": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])),
    "z": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
}


# --------------------------------------------------------------------------- primitives


def loft(sections: np.ndarray, caps: bool = True, periodic: bool = False) -> Prim:
    """Skin a sequence of closed rings.

    Args:
        sections: (S, N, 3) rings, each of N points in the same angular order.
        caps: close the first and last ring with a fan around its centroid
            (ignored when ``periodic``).
        periodic: connect the last ring back to the first (a torus-like sweep).
    Returns:
        A closed :class:`Prim` when ``caps`` or ``periodic``; u runs around the
        rings, v along the sections.
    """
    sec = np.asarray(sections, dtype=np.float64)
    if sec.ndim != 3 or sec.shape[2] != 3 or sec.shape[0] < 2 or sec.shape[1] < 3:
        raise ValueError(f"loft: sections must be (S>=2, N>=3, 3), got {sec.shape}")
    S, N, _ = sec.shape
    ring = np.concatenate([sec, sec[:, :1]], axis=1)
    if periodic:
        ring = np.concatenate([ring, ring[:1]], axis=0)
    S2 = ring.shape[0]
    v = ring.reshape(-1, 3)
    uu, vv = np.meshgrid(np.arange(N + 1) / N, np.arange(S2) / (S2 - 1))
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
    s = np.arange(S2 - 1)[:, None]
    j = np.arange(N)[None, :]
    a = s * (N + 1) + j
    b, c, d = a + 1, a + N + 2, a + N + 1
    faces = [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    verts, uvs = [v], [uv]
    if caps and not periodic:
        n0 = len(v)
        for end in (0, S - 1):
            r = sec[end]
            cen = r.mean(axis=0)
            q = r - cen
            _, _, vt = np.linalg.svd(q, full_matrices=False)
            loc = q @ vt[:2].T
            loc = 0.5 + 0.5 * loc / max(np.abs(loc).max(), 1e-12)
            verts.append(np.concatenate([cen[None], r]))
            uvs.append(np.concatenate([[[0.5, 0.5]], loc]))
            jj = np.arange(N)
            nxt = (jj + 1) % N
            ctr = np.full(N, n0)
            if end == 0:  # the side grid walks ring 0 as j -> j+1: the cap walks it back
                faces.append(np.stack([ctr, n0 + 1 + nxt, n0 + 1 + jj], 1))
            else:
                faces.append(np.stack([ctr, n0 + 1 + jj, n0 + 1 + nxt], 1))
            n0 += N + 1
    return _oriented(np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs))


def box(size, center=(0.0, 0.0, 0.0), R=None, n: int | None = None) -> Prim:
    """Box of extents ``size`` (3,) centred at ``center``, rotated by R, each face an n x n grid.

    ``n`` defaults to one grid cell per ``BOX_CELL`` of the longest extent
    (2 to 8), so that large panels carry enough vertices for colour gradients.
    """
    size = np.asarray(size, dtype=np.float64)
    if size.shape != (3,) or np.any(size <= 0):
        raise ValueError(f"box: size must be 3 positive extents, got {size}")
    if n is None:
        n = int(np.clip(np.ceil(size.max() / BOX_CELL), 2, 8))
    g = np.linspace(-0.5, 0.5, n + 1)
    A, B = np.meshgrid(g, g, indexing="ij")
    A, B = A.ravel(), B.ravel()
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    p00 = (ii * (n + 1) + jj).ravel()
    p10, p11, p01 = p00 + (n + 1), p00 + (n + 1) + 1, p00 + 1
    base_f = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
    uvg = np.stack([A + 0.5, B + 0.5], 1)
    verts, faces, uvs = [], [], []
    off = 0
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        for sgn in (1.0, -1.0):
            q = np.zeros((len(A), 3))
            q[:, k] = 0.5 * sgn
            q[:, i] = A
            q[:, j] = B
            f = base_f if sgn > 0 else base_f[:, ::-1]
            verts.append(q)
            faces.append(f + off)
            uvs.append(uvg)
            off += len(q)
    v = np.concatenate(verts) * size
    if R is not None:
        v = v @ np.asarray(R, dtype=np.float64).T
    v = v + np.asarray(center, dtype=np.float64)
    return Prim(v, np.concatenate(faces).astype(np.int64), np.concatenate(uvs))


def tube(p0, p1, r0: float, r1: float | None = None, n: int = 16, rings: int = 3) -> Prim:
    """Capped cylinder or frustum from point p0 (radius r0) to p1 (radius r1, default r0)."""
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    r1 = r0 if r1 is None else r1
    d = p1 - p0
    L = np.linalg.norm(d)
    if L <= 0 or r0 <= 0 or r1 <= 0:
        raise ValueError(f"tube: needs distinct end points and positive radii, got {p0}, {p1}, {r0}, {r1}")
    e1, e2 = _perp_frame(d / L)
    prof = circle(n)
    secs = [place(prof * ((1 - t) * r0 + t * r1), p0 + t * d, e1, e2) for t in np.linspace(0, 1, rings + 1)]
    return loft(np.stack(secs))


def cone(p0, p1, r0: float, n: int = 16, tip: float = 0.04) -> Prim:
    """Nearly pointed cone from base p0 (radius r0) to p1 (radius ``tip * r0``)."""
    return tube(p0, p1, r0, r0 * tip, n=n, rings=3)


def ellipsoid(center, radii, R=None, n: int = 20, m: int = 12) -> Prim:
    """Ellipsoid of semi-axes ``radii`` (3,) with n segments around y and m rings."""
    radii = np.asarray(radii, dtype=np.float64)
    if radii.shape != (3,) or np.any(radii <= 0):
        raise ValueError(f"ellipsoid: radii must be 3 positive numbers, got {radii}")
    phi = np.linspace(0.03, np.pi - 0.03, m)
    prof = circle(n)
    secs = np.stack([place(prof * np.sin(p), (0, -np.cos(p), 0), (1, 0, 0), (0, 0, 1)) for p in phi])
    pr = loft(secs)
    v = pr.vertices * radii
    if R is not None:
        v = v @ np.asarray(R, dtype=np.float64).T
    return Prim(v + np.asarray(center, dtype=np.float64), pr.faces, pr.uv)


def torus(center, major: float, minor: float, axis: str = "y", n: int = 28, m: int = 12) -> Prim:
    """Torus around ``axis`` through ``center``: ring radius ``major``, tube radius ``minor``."""
    if not 0 < minor < major:
        raise ValueError(f"torus: need 0 < minor < major, got {minor}, {major}")
    t = 2 * np.pi * np.arange(n) / n
    prof = circle(m, minor)
    secs = []
    for a in t:
        radial = np.array([np.cos(a), 0.0, np.sin(a)])
        secs.append(place(prof, major * radial, radial, (0, 1, 0)))
    pr = loft(np.stack(secs), periodic=True)
    R = {"y": np.eye(3), "x": rot("z", np.pi / 2), "z": rot("x", np.pi / 2)}[axis]
    return Prim(pr.vertices @ R.T + np.asarray(center, dtype=np.float64), pr.faces, pr.uv)


def sweep(profile, ts, axis: str = "z", sx=1.0, sy=1.0, dx=0.0, dy=0.0, caps: bool = True) -> Prim:
    """Loft a (N, 2) profile along ``axis`` at positions ``ts`` (S,).

    At each position the profile is scaled by (sx, sy) and offset by (dx, dy)
    in its own plane; all four may be scalars or (S,) arrays. For axis "z" the
    profile's x, y are world x, y; for "x" they are z, y; for "y" they are x, z.
    """
    ts = np.asarray(ts, dtype=np.float64)
    S = len(ts)
    sx, sy, dx, dy = (np.broadcast_to(np.asarray(a, dtype=np.float64), (S,)) for a in (sx, sy, dx, dy))
    ex, ey, ez = _AXES[axis]
    prof = np.asarray(profile, dtype=np.float64)
    secs = np.stack(
        [place(prof * (sx[k], sy[k]) + (dx[k], dy[k]), ts[k] * ez, ex, ey) for k in range(S)]
    )
    return loft(secs, caps=caps)


def extrude(profile, z0: float, z1: float, axis: str = "z") -> Prim:
    """Prism: a (N, 2) star-shaped profile extruded from z0 to z1 along ``axis`` (see :func:`sweep`)."""
    return sweep(profile, [z0, z1], axis=axis)


def hollow_extrude(outer, inner, z0: float, z1: float, axis: str = "z") -> Prim:
    """A profile with one hole, extruded: a closed genus-1 solid.

    ``outer`` and ``inner`` are (N, 2) profiles with the same point count and
    angular order, ``inner`` strictly inside ``outer``.
    """
    outer = np.asarray(outer, dtype=np.float64)
    inner = np.asarray(inner, dtype=np.float64)
    if outer.shape != inner.shape:
        raise ValueError(f"hollow_extrude: outer {outer.shape} and inner {inner.shape} differ")
    ex, ey, ez = _AXES[axis]
    secs = [
        place(outer, z1 * ez, ex, ey),
        place(inner, z1 * ez, ex, ey),
        place(inner, z0 * ez, ex, ey),
        place(outer, z0 * ez, ex, ey),
    ]
    return loft(np.stack(secs), periodic=True)


def shell(rings_outer, rings_inner) -> Prim:
    """A thin open-ended shell (e.g. a lamp shade) made closed: outer rings then inner rings back.

    ``rings_outer`` and ``rings_inner`` are (S, N, 3) with matching order; the
    result is a periodic loft outer[0..S-1], inner[S-1..0] (genus 1).
    """
    ro = np.asarray(rings_outer, dtype=np.float64)
    ri = np.asarray(rings_inner, dtype=np.float64)
    return loft(np.concatenate([ro, ri[::-1]]), periodic=True)


def merge(prims: list[Prim]) -> Prim:
    """Concatenate primitives into one vertex/face/uv set (no welding)."""
    if not prims:
        raise ValueError("merge: no primitives")
    vs, fs, uvs = [], [], []
    off = 0
    for p in prims:
        vs.append(p.vertices)
        fs.append(p.faces + off)
        uvs.append(p.uv)
        off += len(p.vertices)
    return Prim(np.concatenate(vs), np.concatenate(fs), np.concatenate(uvs))
