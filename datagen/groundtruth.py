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

``method="paper"`` is the plain recipe (the stored points, U = 50, no filter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import camera
from .projection import gather, project_points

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
    """

    method: str = "dense"
    U: int = 50
    density: float = 4.0
    min_points: int = 100_000
    max_points: int = 2_000_000
    filter: bool = True
    tolerance: float = 0.01
    votes: int = 7
    iterations: int = 2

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


def see_through_filter(depth: np.ndarray, index: np.ndarray, tolerance: float = 0.01, votes: int = 7,
                       iterations: int = 2) -> tuple[np.ndarray, np.ndarray, int]:
    """Replace see-through specks and fill holes from the 8-neighbourhood.

    Args:
        depth: (V, H, W) float32 camera z, 0 = empty. index: (V, H, W) int64 winning point, -1 = empty.
    Returns:
        new depth, new index (the replaced pixels carry the point of their neighbour of median
        depth, so attributes stay gathered from one point) and the number of pixels changed.
    """
    depth = depth.copy()
    index = index.copy()
    changed = 0
    for _ in range(iterations):
        nd = np.stack([_shifted(depth, dy, dx, 0) for dy, dx in _NEIGHBOURS], axis=1)  # (V, 8, H, W)
        ni = np.stack([_shifted(index, dy, dx, -1) for dy, dx in _NEIGHBOURS], axis=1)
        valid = nd > 0
        closer = valid & (nd < depth[:, None] - tolerance)
        speck = (depth > 0) & (closer.sum(1) >= votes)
        hole = (depth == 0) & (valid.sum(1) >= votes)
        fix = speck | hole
        n_fix = int(fix.sum())
        if n_fix == 0:
            break
        v, y, x = np.nonzero(fix)
        cand = np.where(valid[v, :, y, x], nd[v, :, y, x], np.inf)  # (n, 8)
        order = np.argsort(cand, axis=1)
        n_valid = np.isfinite(cand).sum(1)
        pick = order[np.arange(len(v)), (n_valid - 1) // 2]
        depth[v, y, x] = nd[v, pick, y, x]
        index[v, y, x] = ni[v, pick, y, x]
        changed += n_fix
    return depth, index, changed


def project_maps(points: np.ndarray, colors: np.ndarray, K: np.ndarray, extrinsics: np.ndarray,
                 height: int, width: int, U: int = 50, filter: bool = True, tolerance: float = 0.01,
                 votes: int = 7, iterations: int = 2):
    """Depth, texture and winning index of coloured points in V views.

    Args:
        points: (P, 3) object frame. colors: (P, 3) float in [0, 1].
    Returns:
        depth (V, H, W) float32, texture (V, H, W, 3) uint8, index (V, H, W) int64.
    """
    depth, index = project_points(points, K, extrinsics, height, width, U)
    if filter:
        depth, index, _ = see_through_filter(depth, index, tolerance, votes, iterations)
    rgb = np.clip(np.round(np.asarray(colors, dtype=np.float32) * 255.0), 0, 255).astype(np.uint8)
    texture = gather(index, rgb)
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
    n_obj = obj.reshape(len(obj), -1).sum(1)
    per_view = off.reshape(len(obj), -1).sum(1) / np.maximum(n_obj, 1)
    both = obj & (depth > 0)
    return {
        "threshold": float(threshold),
        "off_fraction": float(off.sum() / max(obj.sum(), 1)),
        "off_fraction_per_view": [round(float(f), 6) for f in per_view],
        "extra_fraction": float(extra.sum() / max(obj.sum(), 1)),
        "mean_abs_error": float(np.abs(depth - ref_depth)[both].mean()) if both.any() else float("nan"),
        "object_pixels": int(obj.sum()),
    }
