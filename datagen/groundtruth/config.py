"""How ground-truth maps are made (:class:`GTConfig`) and the size of the dense projection sample."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import camera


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
            (:func:`datagen.groundtruth.project_points_centred`); None for the nearest point.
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
