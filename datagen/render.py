"""Render one model completely: input RGB views, ground-truth maps, ray-traced check.

``render_model`` turns one normalised :class:`~datagen.mesh.meshdata.Mesh` into one
row of a shard (the schema of docs/DESIGN.md) plus the agreement figures of
the point-projection maps against Mitsuba ray casts, with the settings of a
:class:`~datagen.settings.RenderConfig`. It touches no files.
"""

from __future__ import annotations

import logging
import time
import zlib

import numpy as np

from common import camera
from .groundtruth import agreement, coords_from_depth, project_maps, projection_sample_size, surface_area
from .settings import RenderConfig

__all__ = ["RenderConfig", "add_check_columns", "model_seed", "render_model"]

log = logging.getLogger(__name__)


def model_seed(build_seed: int, key: str) -> int:
    """The seed of one model: a function of the build seed and the model's key only.

    So a model renders the same whatever shard, worker or order it lands in.
    """
    ss = np.random.SeedSequence([int(build_seed) & 0xFFFFFFFF, zlib.crc32(key.encode("utf-8"))])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def add_check_columns(row: dict, stats: dict) -> dict:
    """The per-model ray-cast figures as the shard's extra datasets (NaN when not measured)."""
    row["gt_off_fraction"] = np.float32(stats.get("view_depth_vs_raycast", {}).get("off_fraction", np.nan))
    row["coord_off_fraction"] = np.float32(stats.get("coord_depth_vs_raycast", {}).get("off_fraction", np.nan))
    row["silhouette_iou"] = np.float32(stats.get("silhouette_iou", np.nan))
    return row


def render_model(mesh, config: RenderConfig, seed: int, scene=None) -> tuple[dict, dict]:
    """Everything the training needs for one normalised mesh.

    Args:
        mesh: a normalised Mesh (unit bounding-box diagonal, centred).
        config: render settings. seed: the model's seed (see :func:`model_seed`).
        scene: an existing ``MitsubaScene`` of this mesh to reuse (else one is built).

    Returns:
        row: dict of arrays without the leading N axis: ``rgb`` (Vi,H,W,3) u8, ``mask`` (Vi,H,W)
        bool, ``in_extrinsic`` (Vi,4,4) f32, ``coord`` (Vi,H,W,3) f16, ``coord_mask`` (Vi,H,W) bool,
        ``view_depth`` (8,H,W) f32, ``view_texture`` (8,H,W,3) u8, ``points`` (P,6) f32.
        stats: agreement figures and timings (plain data).
    """
    from .mitsuba import MitsubaScene

    ss = np.random.SeedSequence(seed)
    s_views, s_points, s_dense, s_render = (int(s.generate_state(1)[0]) for s in ss.spawn(4))
    t0 = time.perf_counter()
    in_E = camera.random_views(config.views, s_views, config.elevation_range)

    own_scene = scene is None
    if own_scene:
        scene = MitsubaScene(mesh, resolution=int(config.resolution), sampler=config.sampler)
    try:
        return _render(mesh, config, scene, in_E, (s_points, s_dense, s_render), t0)
    finally:
        if own_scene:
            scene.close()


def _pixel_cast(scene, extrinsics):
    """``cast(views, rows, cols, offsets=None) -> (z, hit)``: the scene's rays through those pixel
    centres (or through the points ``offsets`` of those pixels)."""
    def cast(v, y, x, offsets=None):
        z, hit, _, _ = scene.cast_pixels(extrinsics, v, y, x, offsets=offsets)
        return z, hit
    return cast


def _render(mesh, config: RenderConfig, scene, in_E, seeds, t0):
    """:func:`render_model` with its scene, input views, seeds (points, dense sample, RGB) and start time."""
    res, gt = int(config.resolution), config.gt
    K = camera.intrinsics(res)
    fixed_E = camera.fixed_views()
    s_points, s_dense, s_render = seeds
    timings = {}

    t = time.perf_counter()
    rgb, mask = scene.render_rgb(in_E, spp=config.spp, seed=s_render % (2**31))
    timings["rgb"] = time.perf_counter() - t

    t = time.perf_counter()
    stored, proj_xyz, proj_rgb, proj_nrm = _projection_sample(mesh, config, s_points, s_dense)
    timings["sample"] = time.perf_counter() - t

    t = time.perf_counter()
    all_E = np.concatenate([fixed_E, in_E])
    cast, hint, hint_views, edge_stats = None, None, None, {}
    if gt.method == "dense" and gt.edge_rays:
        cast = _pixel_cast(scene, all_E)
        hint = np.concatenate([np.zeros((len(fixed_E),) + mask.shape[1:], bool), mask])
        hint_views = np.arange(len(all_E)) >= len(fixed_E)
    # the fixed views keep what covers any part of a pixel (gt.fixed_edges), the input views follow the centre
    depth, texture, _ = project_maps(proj_xyz, proj_rgb, K, all_E, res, res, gt, normals=proj_nrm, texture_views=8,
                                     cast=cast, hint_mask=hint, hint_views=hint_views,
                                     coverage_views=np.arange(len(all_E)) < len(fixed_E), stats=edge_stats)
    view_depth, view_texture = depth[:8], texture[:8]
    in_depth = depth[8:]
    timings["project"] = time.perf_counter() - t

    stats = {"projection_points": int(len(proj_xyz))}
    if cast is not None:
        # the silhouette by the pixel-centre rule: the alpha decided only which pixels to cast through
        stats["edge_rays"] = edge_stats
        mask = in_depth > 0
    rc = None
    if config.raycast_check or gt.method == "raycast":
        t = time.perf_counter()
        st = 1 if gt.method == "raycast" else int(config.check_stride)
        rc = (st, *scene.ray_cast(all_E, with_part=False, stride=st)[:3])
        timings["raycast"] = time.perf_counter() - t
        if gt.method == "raycast":
            view_depth, in_depth, view_texture = _raycast_maps(rc, view_texture)
        if config.raycast_check:
            stats.update(_depth_check(rc, view_depth, in_depth, mask))

    t = time.perf_counter()
    coord, coord_mask = coords_from_depth(in_depth, K, in_E)
    if config.raycast_check:
        stats["coord_vs_raycast"] = _coord_check(rc, coord, coord_mask, in_depth, K)
    timings["coord"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    stats["timings"] = {k: round(v, 4) for k, v in timings.items()}

    row = {
        "rgb": rgb,
        "mask": mask,
        "in_extrinsic": in_E.astype(np.float32),
        "coord": coord.astype(np.float16),
        "coord_mask": coord_mask,
        "view_depth": view_depth.astype(np.float32),
        "view_texture": view_texture,
        "points": stored.astype(np.float32),
    }
    return row, stats


def _projection_sample(mesh, config: RenderConfig, s_points: int, s_dense: int):
    """(the stored points (n, 6), and the xyz, colours and normals or None projected into the
    views): the stored sample, plus for the dense method the rest of a sample sized by
    :func:`projection_sample_size`."""
    from . import mesh as meshlib

    gt = config.gt
    s_pos, s_col, s_nrm = meshlib.sample_surface(mesh, config.points, s_points)
    stored = np.concatenate([s_pos, s_col], axis=1).astype(np.float32)
    if gt.method == "paper":
        return stored, s_pos, s_col, None
    n_dense = projection_sample_size(surface_area(mesh), int(config.resolution), gt)
    pos, col, nrm = meshlib.sample_surface(mesh, max(n_dense - config.points, 0), s_dense)
    proj_nrm = np.concatenate([s_nrm, nrm]) if gt.plane_correction else None
    return stored, np.concatenate([s_pos, pos]), np.concatenate([s_col, col]), proj_nrm


def _raycast_maps(rc: tuple, view_texture: np.ndarray):
    """(view depth, input-view depth, view texture) of the ``raycast`` method: the depths of
    the ray cast ``rc`` (stride, depth, hit, position), the texture where it hits."""
    _, rc_depth, rc_hit, _ = rc
    view_depth = np.where(rc_hit[:8], rc_depth[:8], 0).astype(np.float32)
    in_depth = np.where(rc_hit[8:], rc_depth[8:], 0).astype(np.float32)
    view_texture = np.where((view_depth > 0)[..., None], view_texture, 0).astype(np.uint8)
    return view_depth, in_depth, view_texture


def _depth_check(rc: tuple, view_depth: np.ndarray, in_depth: np.ndarray, mask: np.ndarray) -> dict:
    """The depth maps' and the silhouette's agreement with the ray cast ``rc``."""
    st, rc_depth, rc_hit, _ = rc
    sub = (slice(None), slice(None, None, st), slice(None, None, st))
    inter = (mask[sub] & rc_hit[8:]).sum()
    union = (mask[sub] | rc_hit[8:]).sum()
    return {"raycast_check_stride": st,
            "view_depth_vs_raycast": agreement(view_depth[sub], rc_depth[:8], rc_hit[:8]),
            "coord_depth_vs_raycast": agreement(in_depth[sub], rc_depth[8:], rc_hit[8:]),
            "silhouette_iou": float(inter / max(union, 1))}


def _coord_check(rc: tuple, coord: np.ndarray, coord_mask: np.ndarray, in_depth: np.ndarray, K: np.ndarray) -> dict:
    """The object coordinates' distance to the ray cast's hits, beside a pixel's footprint."""
    st, _, rc_hit, rc_pos = rc
    sub = (slice(None), slice(None, None, st), slice(None, None, st))
    cm, cd, cc = coord_mask[sub], in_depth[sub], coord[sub]
    both = cm & rc_hit[8:]
    err = np.linalg.norm(cc - rc_pos[8:], axis=-1)[both]
    # a pixel's footprint at the depth of each compared pixel
    foot = (cd[both] / K[0, 0]) if both.any() else np.zeros(0)
    return {
        "mean_error": float(err.mean()) if err.size else float("nan"),
        "mean_pixel_footprint": float(foot.mean()) if foot.size else float("nan"),
        "fraction_over_0.02": float((err > 0.02).mean()) if err.size else float("nan"),
    }
