"""Validation shared by all formats: shapes, dtypes, finite vertices, indices in range, the face
cap; degenerate faces and unused vertices are dropped."""

from __future__ import annotations

import logging

import numpy as np

from .meshdata import Mesh, MeshPart

from .errors import MeshError, display_path

log = logging.getLogger(__package__)

#: A face is degenerate when twice its area is at most this times the squared
#: bounding-box diagonal (or exactly zero, or it repeats a vertex).
_DEGENERATE_REL = 1e-20


def validate_mesh(mesh: Mesh, *, max_faces: int | None = None) -> Mesh:
    """Check a :class:`Mesh` and return a cleaned copy.

    Checks array shapes and dtypes, finite vertices, face indices in range,
    positive total area and the face count; drops degenerate faces and unused
    vertices. Raises :class:`MeshError` naming ``mesh.source``.
    """
    return _clean_mesh(mesh, max_faces)


def _clean_mesh(mesh: Mesh, max_faces: int | None) -> Mesh:
    """Validate every part, drop degenerate faces and unused vertices."""
    src = mesh.source
    if not mesh.parts:
        raise MeshError(src, "no faces")
    checked = _checked_parts(src, mesh.parts)
    n_tri = sum(len(f) for _, _, f in checked)
    if max_faces is not None and n_tri > max_faces:
        raise MeshError(src, f"too many faces: {n_tri} triangles, more than max_faces={max_faces}")
    diag2 = _squared_diagonal(src, checked)
    parts = []
    dropped = 0
    for p, v, f in checked:
        part, nbad = _clean_part(src, p, v, f, diag2)
        dropped += nbad
        if part is not None:
            parts.append(part)
    if not parts:
        raise MeshError(src, f"zero total surface area: all {n_tri} faces are degenerate")
    if dropped:
        log.info("%s: dropped %d degenerate faces of %d", display_path(src), dropped, n_tri)
    return Mesh(parts=parts, source=src, degraded=tuple(mesh.degraded))


def _checked_parts(src, parts) -> list:
    """``(part, vertices float64, faces int64)`` of every part with faces, after the shape,
    dtype and index checks."""
    checked = []
    for p in parts:
        v = np.asarray(p.vertices)
        f = np.asarray(p.faces)
        if v.ndim != 2 or v.shape[1] != 3:
            raise MeshError(src, f"part {p.name!r}: vertices must be (n, 3), got {v.shape}")
        if f.size == 0:
            continue
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshError(src, f"part {p.name!r}: faces must be (m, 3), got {f.shape}")
        if not np.issubdtype(f.dtype, np.integer):
            raise MeshError(src, f"part {p.name!r}: face indices must be integers, got {f.dtype}")
        f = f.astype(np.int64, copy=False)
        if f.min() < 0 or f.max() >= len(v):
            raise MeshError(
                src,
                f"part {p.name!r}: face index out of range (indices {f.min()}..{f.max()}, {len(v)} vertices)",
            )
        v = v.astype(np.float64, copy=False)
        checked.append((p, v, f))
    if not checked:
        raise MeshError(src, "no faces")
    return checked


def _squared_diagonal(src, checked) -> float:
    """The squared bounding-box diagonal of the used vertices; refuses non-finite or huge ones."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for p, v, f in checked:
        used = v[np.bincount(f.ravel(), minlength=len(v)) > 0]
        finite = np.isfinite(used).all(1)
        if not finite.all():
            raise MeshError(
                src,
                f"part {p.name!r}: non-finite vertex coordinates (NaN or inf) in {int((~finite).sum())} used vertices",
            )
        lo = np.minimum(lo, used.min(0))
        hi = np.maximum(hi, used.max(0))
    with np.errstate(over="ignore", invalid="ignore"):
        extent = hi - lo
    scale = float(np.abs(extent).max()) if np.isfinite(extent).all() else float("inf")
    diag = scale * float(np.linalg.norm(extent / scale)) if 0 < scale < float("inf") else scale
    if not diag < 1e150:  # its square (the degenerate-face test) must stay finite
        raise MeshError(src, f"vertex coordinates are too large (bounding box extent {extent.tolist()})")
    return diag ** 2


def _clean_part(src, p: MeshPart, v: np.ndarray, f: np.ndarray, diag2: float):
    """(the part without its degenerate faces and unused vertices, or None if no face is left;
    the number of faces dropped)."""
    a = v[f[:, 0]]
    cr = np.cross(v[f[:, 1]] - a, v[f[:, 2]] - a)
    area2 = np.linalg.norm(cr, axis=1)
    good = (area2 > _DEGENERATE_REL * diag2) & (area2 > 0)
    good &= (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    nbad = int(len(f) - good.sum())
    if nbad:
        f = f[good]
    if len(f) == 0:
        return None, nbad
    mask = np.bincount(f.ravel(), minlength=len(v)) > 0
    if mask.all():  # already compact (the OBJ reader's parts are)
        used = np.arange(len(v))
        faces = f
    else:
        used = np.flatnonzero(mask)
        remap = np.cumsum(mask) - 1
        faces = remap[f].astype(np.int64)
    uv = None
    if p.uv is not None:
        uv = np.asarray(p.uv, dtype=np.float64)
        if uv.shape != (len(v), 2):
            raise MeshError(src, f"part {p.name!r}: uv must be ({len(v)}, 2), got {uv.shape}")
        uv = uv[used]
        bad_uv = ~np.isfinite(uv).all(1)
        if bad_uv.any():
            log.warning("%s: part %r: %d non-finite texture coordinates set to 0", display_path(src), p.name, int(bad_uv.sum()))
            uv = uv.copy()
            uv[bad_uv] = 0.0
    vc = None
    if p.vertex_colors is not None:
        vc = np.asarray(p.vertex_colors, dtype=np.float32)
        if vc.shape != (len(v), 3):
            raise MeshError(src, f"part {p.name!r}: vertex_colors must be ({len(v)}, 3), got {vc.shape}")
        vc = np.clip(np.nan_to_num(vc[used], nan=0.0), 0.0, 1.0)
    tex = p.texture
    if tex is not None:
        tex = np.asarray(tex)
        if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8 or tex.size == 0:
            raise MeshError(src, f"part {p.name!r}: texture must be (h, w, 3) uint8, got {tex.shape} {tex.dtype}")
    color = np.clip(np.nan_to_num(np.asarray(p.color, dtype=np.float32).reshape(-1)[:3], nan=0.7), 0, 1)
    if color.shape != (3,):
        raise MeshError(src, f"part {p.name!r}: color must have 3 values, got {np.asarray(p.color).shape}")
    part = MeshPart(vertices=v[used], faces=faces, uv=uv, vertex_colors=vc, color=color, texture=tex, name=p.name)
    return part, nbad
