"""Ground-truth maps of coloured points in V views (:func:`project_maps`), object-coordinate
images of depth maps and the agreement of maps with a ray cast."""

from __future__ import annotations

import numpy as np

from common import camera
from .config import GTConfig
from .edges import cover_edges, edge_pixels, resolve_edges
from .filters import see_through_filter
from .planes import plane_depth
from common.projection import gather, project_points, project_points_centred


def project_maps(points: np.ndarray, colors: np.ndarray, K: np.ndarray, extrinsics: np.ndarray,
                 height: int, width: int, gt: GTConfig | None = None, *, normals: np.ndarray | None = None,
                 texture_views: int | None = None, cast=None, hint_mask: np.ndarray | None = None,
                 hint_views=None, coverage_views=None, stats: dict | None = None):
    """Depth, texture and winning index of coloured points in V views.

    Args:
        points: (P, 3) object frame. colors: (P, 3) float in [0, 1].
        gt: how the maps are made (default ``GTConfig()``): its ``U``; the see-through filter
            (``filter``, ``tolerance``, ``votes``, ``iterations``) and the pixel-centre point
            (``centre_tolerance``), both off for the ``paper`` method; ``max_correction`` and
            ``edge_tolerance``.
        normals: (P, 3) unit normals; when given, depth is taken at the pixel centre on the
            winning point's tangent plane (:func:`plane_depth`).
        texture_views: gather the texture of the first ``texture_views`` views only (None: all).
        cast: ``cast(views, rows, cols, offsets=None) -> (z, hit)``, a ray cast through pixel
            centres (or through the points ``offsets`` (N, 2) of the pixels); when given, the edge
            pixels (:func:`edge_pixels` with ``gt.edge_tolerance``, ``hint_mask`` and
            ``hint_views``) are decided by it (:func:`resolve_edges`), and, with
            ``gt.fixed_edges == "coverage"``, every object pixel of the views ``coverage_views``
            ((V,) bool) is decided by its centre ray as well, and the edge pixels of those views
            that their centre ray leaves empty by ``gt.coverage_rays`` squared rays each
            (:func:`cover_edges`).
        stats: a dict that receives the counts of :func:`resolve_edges`.
    Returns:
        depth (V, H, W) float32, texture (V or texture_views, H, W, 3) uint8, index (V, H, W) int64.
    """
    gt = GTConfig() if gt is None else gt
    plain = gt.method == "paper"
    if plain or gt.centre_tolerance is None:
        depth, index = project_points(points, K, extrinsics, height, width, gt.U)
    else:
        depth, index = project_points_centred(points, K, extrinsics, height, width, gt.U, gt.centre_tolerance)
    if gt.filter and not plain:
        depth, index, _ = see_through_filter(depth, index, gt.tolerance, gt.votes, gt.iterations)
    if normals is not None:
        depth = plane_depth(depth, index, np.asarray(points, np.float64), np.asarray(normals, np.float64), K,
                            np.asarray(extrinsics, np.float64), gt.max_correction)
    if cast is not None:
        edge = edge_pixels(depth, gt.edge_tolerance, hint_mask, hint_views)
        cover = gt.fixed_edges == "coverage" and coverage_views is not None
        if cover:
            views = np.asarray(coverage_views, bool)[:, None, None]
            # every object pixel of a coverage view is decided by its centre ray too: a hole a pixel wide
            # (a window) leaves no depth step among the projected points around it
            edge = edge | ((depth > 0) & views)
        before = index
        depth, index, counts = resolve_edges(depth, index, edge, cast, points, normals, K, extrinsics,
                                             gt.edge_tolerance, gt.max_correction)
        if cover:
            depth, index, covered = cover_edges(depth, index, before, edge & (depth <= 0) & views, cast, points,
                                                normals, K, extrinsics, gt.coverage_rays, gt.edge_tolerance,
                                                gt.max_correction)
            counts.update(covered)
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
