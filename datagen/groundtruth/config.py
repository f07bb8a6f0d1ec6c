"""How ground-truth maps are made (:class:`GTConfig`, declared in :mod:`datagen.settings`) and the
size of the dense projection sample."""

from __future__ import annotations

import numpy as np

from common import camera
from ..settings import GTConfig

__all__ = ["GTConfig", "projection_sample_size", "surface_area"]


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
