"""Joint fusion of the 8 completed views into one point cloud, and its outlier filters.

All functions are numpy/scipy array functions (callers convert torch tensors).
Frames and units follow docs/DESIGN.md: depth maps hold camera-space z in
object units (0 = empty), extrinsics are world-to-camera ``[R | t]`` of the 8
fixed views, pixels are back-projected through their centres
(:func:`common.camera.depth_to_points`), and a point projects to pixel
``(floor(u), floor(v))``.

The three fused shapes of the paper:

* ``S_d``: :func:`fuse_depth` of the MDCN depth maps (geometry only).
* ``S_dt``: :func:`fuse_textured`, depth and texture from the same net (MTDCN),
  colour read at the same pixel.
* ``S_d+t``: :func:`fuse_depth_with_texture`, geometry from MDCN, colour from
  MTDCN; a valid depth pixel whose texture pixel is invalid takes the colour of
  the nearest valid texture pixel of the same view.

Filters (each switchable in :class:`FusionConfig`, applied by :func:`fuse` in
this order):

1. :func:`vote_filter`: multi-view voting (silhouette test of the authors' code,
   optionally depth-consistent), with the authors' fallback to the unfiltered
   cloud when fewer than 2048 points survive. (The authors crop each view to
   the box before voting; voting is per point, so the order only changes which
   count the fallback sees.)
2. :func:`box_crop`: keep points inside ``[-0.52, 0.52]^3``.
3. :func:`radius_outlier_filter`: drop points with fewer than 6 other points
   within radius 0.012 (skipped below 500 points).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from common import camera
from common.projection import NEAR  # points closer than this to a camera plane do not project

log = logging.getLogger(__name__)

@dataclass
class FusionConfig:
    """Which outlier filters :func:`fuse` applies, and their parameters.

    Defaults are the paper's and the authors' code's values.
    """

    vote: bool = True
    """Apply :func:`vote_filter` (paper: on)."""
    vote_threshold: int = 5
    """Keep a point whose vote count reaches this value (authors: ``votes >= 5``)."""
    vote_start: int = 1
    """Initial vote count of every point, i.e. its own view's vote (paper: 1)."""
    vote_depth_consistent: bool = False
    """Count a vote only where the point is not in front of the other view's visible
    surface by more than ``vote_depth_tolerance`` (off: the authors' silhouette test)."""
    vote_depth_tolerance: float = 0.02
    """Depth tolerance (object units) of the depth-consistent test. 0.02 is about
    5 pixel footprints at 256 x 256 (a pixel spans about 2 / 480 = 0.0042 at the
    object centre), loose enough for depth noise of predicted maps at grazing angles."""
    vote_fallback_min_points: int = 2048
    """If fewer points survive voting, keep the unfiltered cloud (authors: 2048)."""
    box: bool = True
    """Apply :func:`box_crop` (authors: on)."""
    box_half: float = 0.52
    """Half side of the crop box centred on the origin (authors: 0.52)."""
    radius: bool = True
    """Apply :func:`radius_outlier_filter` (paper: on)."""
    radius_radius: float = 0.012
    """Neighbourhood radius in object units (paper: 0.012)."""
    radius_min_neighbors: int = 6
    """Minimum number of *other* points within the radius (paper: 6)."""
    radius_min_points: int = 500
    """Skip the radius filter when fewer points remain (authors: 500)."""

    def __post_init__(self):
        if self.vote_threshold < 0 or self.vote_start < 0:
            raise ValueError("FusionConfig: vote_threshold and vote_start must be >= 0")
        if self.vote_depth_tolerance < 0:
            raise ValueError("FusionConfig: vote_depth_tolerance must be >= 0")
        if self.box_half <= 0:
            raise ValueError("FusionConfig: box_half must be > 0")
        if self.radius_radius <= 0 or self.radius_min_neighbors < 0:
            raise ValueError("FusionConfig: radius_radius must be > 0 and radius_min_neighbors >= 0")


# ----------------------------------------------------------------------------
# input checks


def _check_depth(depth, name="depth") -> np.ndarray:
    depth = np.asarray(depth)
    if depth.ndim != 3:
        raise ValueError(f"{name} must be (V, H, W) camera z, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"{name} must be a float array, got {depth.dtype}")
    return depth


def _cameras(depth, K, extrinsics):
    """Default K (f = 1.875 W) and the 8 fixed views; check shapes."""
    V, H, W = depth.shape
    K = camera.intrinsics(W, H) if K is None else np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {K.shape}")
    E = camera.fixed_views() if extrinsics is None else np.asarray(extrinsics, dtype=np.float64)
    if E.shape != (V, 4, 4):
        raise ValueError(f"extrinsics must be ({V}, 4, 4) for depth {depth.shape}, got {E.shape}")
    return K, E


def _check_texture(texture, depth, name="texture") -> np.ndarray:
    texture = np.asarray(texture)
    if texture.shape != depth.shape + (3,):
        raise ValueError(f"{name} must be {depth.shape + (3,)} uint8, got {texture.shape}")
    if texture.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8 (0..255), got {texture.dtype}")
    return texture


def _check_points(points, name="points") -> np.ndarray:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"{name} must be (N, 3) (or (N, 3 + C)), got shape {points.shape}")
    return points


# ----------------------------------------------------------------------------
# back-projection and colour


def fuse_depth(depth, K=None, extrinsics=None):
    """Direct fusion (``S_d``): back-project every non-zero depth pixel through its centre.

    Args:
        depth: (V, H, W) float camera z in object units, 0 = empty.
        K: (3, 3) intrinsics; default ``common.camera.intrinsics(W, H)``.
        extrinsics: (V, 4, 4) world-to-camera; default the 8 fixed views.

    Returns:
        points: (M, 3) float32 object frame, and ``pix``: (M, 3) int64
        ``(view, v, u)`` of each point's pixel, in row-major order of the maps.
    """
    depth = _check_depth(depth)
    K, E = _cameras(depth, K, extrinsics)
    pts, pix = camera.depth_to_points(depth, K, E)
    return pts.astype(np.float32), pix


def nearest_valid_fill(texture, texture_valid, views=None) -> np.ndarray:
    """Give every invalid texture pixel the colour of the nearest valid pixel of its view.

    Nearest in Euclidean pixel distance (``scipy.ndimage.distance_transform_edt``
    with ``return_indices``); ties go to whichever pixel the transform picks.
    A view without any valid pixel becomes black (a warning is logged).

    Args:
        texture: (V, H, W, 3) uint8. texture_valid: (V, H, W) bool.
        views: optional iterable of view indices to fill (default all); other
            views are copied unchanged.
    Returns:
        (V, H, W, 3) uint8, a filled copy.
    """
    texture = np.asarray(texture)
    valid = np.asarray(texture_valid, dtype=bool)
    if texture.ndim != 4 or texture.shape[3] != 3:
        raise ValueError(f"texture must be (V, H, W, 3), got {texture.shape}")
    if valid.shape != texture.shape[:3]:
        raise ValueError(f"texture_valid must be {texture.shape[:3]}, got {valid.shape}")
    out = texture.copy()
    for view in range(valid.shape[0]) if views is None else views:
        vv = valid[view]
        if vv.all():
            continue
        if not vv.any():
            log.warning("texture view %d has no valid pixel: it becomes black", view)
            out[view] = 0
            continue
        _, (iv, iu) = distance_transform_edt(~vv, return_indices=True)
        out[view] = texture[view][iv, iu]
    return out


def _colours(texture, pix, texture_valid):
    """(M, 3) float32 colours in [0, 1] at ``pix``, invalid pixels filled from the nearest valid one."""
    view, v, u = pix[:, 0], pix[:, 1], pix[:, 2]
    rgb = texture[view, v, u]
    if texture_valid is not None:
        valid = np.asarray(texture_valid, dtype=bool)
        if valid.shape != texture.shape[:3]:
            raise ValueError(f"texture_valid must be {texture.shape[:3]}, got {valid.shape}")
        bad = ~valid[view, v, u]
        if bad.any():
            filled = nearest_valid_fill(texture, valid, views=np.unique(view[bad]))
            rgb[bad] = filled[view[bad], v[bad], u[bad]]
            log.debug("filled %d depth pixels with invalid texture from the nearest valid pixel", int(bad.sum()))
    return rgb.astype(np.float32) / np.float32(255.0)


def fuse_textured(depth, texture, K=None, extrinsics=None, texture_valid=None):
    """Joint fusion ``S_dt``: depth and texture from the same net, colour read at each depth pixel.

    Args:
        depth: (V, H, W) float camera z, 0 = empty.
        texture: (V, H, W, 3) uint8.
        K, extrinsics: as in :func:`fuse_depth` (defaults: f = 1.875 W, the 8 fixed views).
        texture_valid: optional (V, H, W) bool; where given, a depth pixel whose
            texture is invalid takes the nearest valid texture pixel of its view.

    Returns:
        (M, 6) float32: object-frame xyz, then rgb in [0, 1].
    """
    depth = _check_depth(depth)
    texture = _check_texture(texture, depth)
    pts, pix = fuse_depth(depth, K, extrinsics)
    return np.concatenate([pts, _colours(texture, pix, texture_valid)], axis=1)


def fuse_depth_with_texture(depth, texture, texture_valid=None, K=None, extrinsics=None):
    """Joint fusion ``S_d+t``: geometry from one net (MDCN), colour from another (MTDCN).

    The shape equals ``S_d`` (:func:`fuse_depth` of ``depth``). Each point takes
    the texture at its pixel; where that texture pixel is invalid (the nets
    disagree near edges) it takes the nearest valid texture pixel of the same
    view (Euclidean pixel distance).

    Args:
        depth: (V, H, W) float camera z from MDCN, 0 = empty.
        texture: (V, H, W, 3) uint8 from MTDCN.
        texture_valid: (V, H, W) bool where the texture is valid (e.g. MTDCN's
            own depth > 0). None: valid where any channel is non-zero.
        K, extrinsics: as in :func:`fuse_depth`.

    Returns:
        (M, 6) float32: object-frame xyz, then rgb in [0, 1].
    """
    depth = _check_depth(depth)
    texture = _check_texture(texture, depth)
    if texture_valid is None:
        texture_valid = texture.any(axis=-1)
    pts, pix = fuse_depth(depth, K, extrinsics)
    return np.concatenate([pts, _colours(texture, pix, texture_valid)], axis=1)


def partial_from_coords(coord, mask, rgb=None):
    """Partial shape ``P_d`` (or ``P_dt``) from an object-coordinate image.

    The coordinates are already object-frame points: this only gathers them.

    Args:
        coord: (H, W, 3) float object-frame xyz per pixel.
        mask: (H, W) bool, where ``coord`` is valid.
        rgb: optional (H, W, 3) uint8 input image.

    Returns:
        (M, 3) float32 xyz, or (M, 6) float32 xyz + rgb in [0, 1], in row-major pixel order.
    """
    coord = np.asarray(coord)
    mask = np.asarray(mask, dtype=bool)
    if coord.ndim != 3 or coord.shape[2] != 3:
        raise ValueError(f"coord must be (H, W, 3), got {coord.shape}")
    if mask.shape != coord.shape[:2]:
        raise ValueError(f"mask must be {coord.shape[:2]}, got {mask.shape}")
    pts = coord[mask].astype(np.float32)
    if rgb is None:
        return pts
    rgb = np.asarray(rgb)
    if rgb.shape != coord.shape or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be {coord.shape} uint8, got {rgb.shape} {rgb.dtype}")
    return np.concatenate([pts, rgb[mask].astype(np.float32) / np.float32(255.0)], axis=1)


# ----------------------------------------------------------------------------
# filters


def vote_filter(points, pix_view, depth, K=None, extrinsics=None, threshold=5, start=1, depth_tolerance=None):
    """Multi-view voting: keep points that the other views do not see in free space.

    Every point starts with ``start`` votes (its own view). It is projected
    into each *other* view ``j`` (pixel ``floor(u), floor(v)``) and gains one
    vote from ``j`` when:

    * silhouette test (``depth_tolerance=None``, the authors' rule): it projects
      outside the image (or behind the camera), or onto a foreground pixel
      (``depth[j] > 0``);
    * depth-consistent test (``depth_tolerance=tol``): it projects outside the
      image, or onto a foreground pixel and is not in front of that view's
      visible surface by more than ``tol``: ``z_j >= depth[j][pixel] - tol``,
      where ``z_j`` is the point's camera z in view ``j``. A point in front of
      the visible surface lies in space the view saw as empty; a point behind
      it is merely occluded, which is consistent.

    A view that projects the point onto background never votes (the point is
    in free space there). The point is kept when its votes reach ``threshold``.

    Args:
        points: (N, 3) float object frame.
        pix_view: (N,) int index of the view each point came from (-1 or V: none,
            then all views may vote).
        depth: (V, H, W) float camera z, 0 = empty (the maps the points came from).
        K, extrinsics: (3, 3), (V, 4, 4); defaults f = 1.875 W and the 8 fixed views.
        threshold, start: integer vote threshold and initial votes.
        depth_tolerance: None (silhouette test) or a tolerance in object units.

    Returns:
        (N,) bool keep mask.
    """
    depth = _check_depth(depth)
    K, E = _cameras(depth, K, extrinsics)
    pts = _check_points(points)[:, :3].astype(np.float64, copy=False)
    pix_view = np.asarray(pix_view)
    if pix_view.shape != (pts.shape[0],):
        raise ValueError(f"pix_view must be ({pts.shape[0]},), got {pix_view.shape}")
    V, H, W = depth.shape
    flat = depth.reshape(V, -1)
    P = K @ E[:, :3, :]  # (V, 3, 4): pixel-homogeneous projection
    votes = np.full(pts.shape[0], int(start), dtype=np.int32)
    for j in range(V):
        q = pts @ P[j, :, :3].T + P[j, :, 3]
        z = q[:, 2]
        front = z > NEAR
        zs = np.where(front, z, 1.0)
        u = np.floor(q[:, 0] / zs)
        v = np.floor(q[:, 1] / zs)
        inside = front & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        lin = np.where(inside, v * W + u, 0).astype(np.int64)
        d = flat[j][lin]
        fg = inside & (d > 0)
        if depth_tolerance is None:
            vote = ~inside | fg
        else:
            # camera z of the point in view j equals q_z (third row of K is (0, 0, 1))
            vote = ~inside | (fg & (z >= d - float(depth_tolerance)))
        vote &= pix_view != j
        votes += vote
    return votes >= int(threshold)


def radius_outlier_filter(points, radius=0.012, min_neighbors=6):
    """Keep points with at least ``min_neighbors`` *other* points within ``radius``.

    Same rule as Open3D's ``remove_radius_outlier(nb_points, radius)`` used by
    the authors (its count includes the point itself and must exceed
    ``nb_points``). Distances are Euclidean in object units; "within" means
    ``<= radius``. Duplicated points count as neighbours of each other.

    Implementation: a ``scipy.spatial.cKDTree`` query of the ``min_neighbors + 1``
    nearest points (the point itself included) bounded by ``radius``: a point is
    kept when the last of them is within the radius. This gives the same mask as
    counting with ``query_ball_point(..., return_length=True)`` but stops at
    ``min_neighbors + 1`` neighbours instead of visiting every point in the ball
    (dense fused clouds have hundreds).

    Args:
        points: (N, 3) float object frame (extra columns ignored).
    Returns:
        (N,) bool keep mask.
    """
    pts = _check_points(points)[:, :3].astype(np.float64, copy=False)
    n = pts.shape[0]
    k = int(min_neighbors) + 1
    if n == 0:
        return np.zeros(0, dtype=bool)
    if k == 1:
        return np.ones(n, dtype=bool)
    if n < k:
        return np.zeros(n, dtype=bool)
    tree = cKDTree(pts)
    # distance_upper_bound is exclusive: nudge it so that "<= radius" counts
    bound = np.nextafter(float(radius), np.inf)
    d, _ = tree.query(pts, k=[k], distance_upper_bound=bound, workers=-1)
    return np.isfinite(d[:, 0])


def box_crop(points, half=0.52):
    """(N,) bool mask of points with every coordinate in ``[-half, half]`` (object frame)."""
    pts = _check_points(points)[:, :3]
    return np.all(np.abs(pts) <= half, axis=1)


def fuse(depth, texture=None, K=None, extrinsics=None, config: FusionConfig | None = None,
         texture_valid=None, return_pix=False):
    """Fuse V completed views into one cloud and apply the configured filters.

    Order: back-projection (``S_d``, or ``S_dt`` / ``S_d+t`` with texture),
    then :func:`vote_filter` (with the fallback to the unfiltered cloud when
    fewer than ``config.vote_fallback_min_points`` survive), :func:`box_crop`,
    :func:`radius_outlier_filter` (skipped below ``config.radius_min_points``).

    Args:
        depth: (V, H, W) float camera z, 0 = empty.
        texture: optional (V, H, W, 3) uint8 texture maps.
        K, extrinsics: (3, 3), (V, 4, 4); defaults f = 1.875 W and the 8 fixed views.
        config: :class:`FusionConfig`; default the paper's settings.
        texture_valid: optional (V, H, W) bool; where given, depth pixels with
            invalid texture take the nearest valid texture pixel (``S_d+t``).
        return_pix: also return the (M, 3) int64 ``(view, v, u)`` of kept points.

    Returns:
        (M, 3) float32 xyz, or (M, 6) float32 xyz + rgb in [0, 1] when
        ``texture`` is given; object frame. With ``return_pix``: ``(cloud, pix)``.
    """
    cfg = FusionConfig() if config is None else config
    depth = _check_depth(depth)
    K, E = _cameras(depth, K, extrinsics)
    pts, pix = fuse_depth(depth, K, E)
    if texture is not None:
        texture = _check_texture(texture, depth)
        cloud = np.concatenate([pts, _colours(texture, pix, texture_valid)], axis=1)
    else:
        cloud = pts
    n0 = cloud.shape[0]
    if cfg.vote and n0:
        tol = cfg.vote_depth_tolerance if cfg.vote_depth_consistent else None
        keep = vote_filter(pts, pix[:, 0], depth, K, E, cfg.vote_threshold, cfg.vote_start, tol)
        kept = int(keep.sum())
        if kept < cfg.vote_fallback_min_points:
            log.info("voting kept %d of %d points (< %d): keeping the unfiltered cloud",
                     kept, n0, cfg.vote_fallback_min_points)
        else:
            cloud, pix = cloud[keep], pix[keep]
            log.debug("voting kept %d of %d points", kept, n0)
    if cfg.box and cloud.shape[0]:
        keep = box_crop(cloud, cfg.box_half)
        cloud, pix = cloud[keep], pix[keep]
    if cfg.radius:
        if cloud.shape[0] < cfg.radius_min_points:
            log.info("radius filter skipped: %d points < %d", cloud.shape[0], cfg.radius_min_points)
        else:
            keep = radius_outlier_filter(cloud, cfg.radius_radius, cfg.radius_min_neighbors)
            cloud, pix = cloud[keep], pix[keep]
    log.debug("fused %d of %d back-projected points", cloud.shape[0], n0)
    return (cloud, pix) if return_pix else cloud
