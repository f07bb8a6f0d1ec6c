"""Normalisation into the unit frame: bounding-box centre at the origin, unit box diagonal."""

from __future__ import annotations

import numpy as np

from .meshdata import Mesh, MeshPart

from .errors import MeshError


def normalise(mesh: Mesh) -> Mesh:
    """A new Mesh centred on its bounding-box centre with a unit box diagonal.

    The box is that of the vertices that faces use, over all parts. Computed
    in float64: ``v' = (v - centre) / diagonal``. Texture, uv and colours are
    shared with the input (not copied).

    Raises:
        MeshError: no faces, non-finite bounds or a zero diagonal.
    """
    if not mesh.parts or mesh.n_faces == 0:
        raise MeshError(mesh.source, "mesh has no faces")
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for p in mesh.parts:
        if len(p.faces):
            used = np.asarray(p.vertices, dtype=np.float64)[np.unique(p.faces)]
            lo = np.minimum(lo, used.min(0))
            hi = np.maximum(hi, used.max(0))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise MeshError(mesh.source, "non-finite bounding box")
    centre = (lo + hi) * 0.5
    extent = hi - lo
    # Scale the extent before the norm so that 1e300-sized boxes do not overflow.
    scale = np.abs(extent).max()
    diag = scale * np.linalg.norm(extent / scale) if scale > 0 else 0.0
    if not np.isfinite(diag) or diag <= 0:
        raise MeshError(mesh.source, "bounding box has zero diagonal")
    parts = []
    for p in mesh.parts:
        v = (np.asarray(p.vertices, dtype=np.float64) - centre) / diag
        parts.append(
            MeshPart(
                vertices=v,
                faces=p.faces,
                uv=p.uv,
                vertex_colors=p.vertex_colors,
                color=p.color,
                texture=p.texture,
                name=p.name,
            )
        )
    return Mesh(parts=parts, source=mesh.source, degraded=mesh.degraded)
