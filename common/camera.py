"""Camera geometry: the one convention of the project (see docs/DESIGN.md).

Pinhole camera, OpenCV axes (x right, y down, z forward). Extrinsics are
world-to-camera 4x4 matrices ``[R | t]`` with ``x_cam = R @ x_obj + t``; the
world frame is the normalised object frame. Pixel ``(u, v)`` covers
``[u, u+1) x [v, v+1)``; its centre is ``(u + 0.5, v + 0.5)``. Depth is the
camera-space z (not the ray length), and 0 means empty.

Everything here is numpy; ``recon.ops.geometry`` holds the torch twins of
``project``/``unproject`` and a test proves them equal.
"""

from __future__ import annotations

import numpy as np

#: Camera distance from the object centre (object units).
CAMERA_DISTANCE = 2.0
#: Focal length in pixels is ``FOCAL_FACTOR * width`` (480 px at 256 x 256).
FOCAL_FACTOR = 1.875
#: Default up vector of every camera.
UP = (0.0, 1.0, 0.0)
#: Signs of the 8 fixed cube-vertex views, in the authors' order.
FIXED_VIEW_SIGNS = np.array(
    [
        (+1, -1, -1),
        (+1, -1, +1),
        (+1, +1, +1),
        (+1, +1, -1),
        (-1, +1, -1),
        (-1, +1, +1),
        (-1, -1, +1),
        (-1, -1, -1),
    ],
    dtype=np.float64,
)
#: Default elevation band (degrees) of the random input views.
DEFAULT_ELEVATION_RANGE = (-30.0, 60.0)


def pinhole_intrinsics(focal: float, width: int, height: int) -> np.ndarray:
    """(3, 3) float64 intrinsics of square pixels of focal length ``focal`` (pixels), principal
    point at the image centre ``(W / 2, H / 2)``."""
    return np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])


def intrinsics(width: int = 256, height: int | None = None) -> np.ndarray:
    """(3, 3) float64 intrinsic matrix: f = 1.875 W, principal point at the image centre."""
    if height is None:
        height = width
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width} x {height}")
    return pinhole_intrinsics(FOCAL_FACTOR * width, width, height)


def extrinsic_matrix(rotation, translation) -> np.ndarray:
    """(4, 4) float64 world-to-camera matrix ``[R | t]`` of a rotation (3, 3) and translation (3,)."""
    E = np.eye(4)
    E[:3, :3] = rotation
    E[:3, 3] = translation
    return E


def look_at(eye, target=(0.0, 0.0, 0.0), up=UP) -> np.ndarray:
    """World-to-camera (4, 4) float64 matrix of a camera at ``eye`` looking at ``target``.

    OpenCV axes: z points from the eye to the target, x = z cross up (right),
    y = z cross x (down in the image).
    """
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    z = target - eye
    nz = np.linalg.norm(z)
    if nz == 0:
        raise ValueError("look_at: eye and target coincide")
    z = z / nz
    x = np.cross(z, up)
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError(f"look_at: view direction {z} is parallel to the up vector {up}")
    x = x / nx
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return extrinsic_matrix(R, -R @ eye)


def fixed_view_positions(distance: float = CAMERA_DISTANCE) -> np.ndarray:
    """(8, 3) camera centres of the fixed views: ``distance/sqrt(3) * (sx, sy, sz)``."""
    return FIXED_VIEW_SIGNS * (distance / np.sqrt(3.0))


def fixed_views(distance: float = CAMERA_DISTANCE) -> np.ndarray:
    """(8, 4, 4) world-to-camera matrices of the fixed cube-vertex views."""
    return np.stack([look_at(p) for p in fixed_view_positions(distance)])


def random_view_positions(
    n: int,
    seed: int | np.random.Generator,
    elevation_range: tuple[float, float] = DEFAULT_ELEVATION_RANGE,
    distance: float = CAMERA_DISTANCE,
) -> np.ndarray:
    """(n, 3) camera centres uniform in area on the sphere band ``elevation_range`` (degrees).

    Elevation is the angle above the x-z plane (y up); azimuth is uniform.
    The band is clipped to +-89 degrees so that ``look_at`` with up (0, 1, 0)
    is always defined.
    """
    lo, hi = (float(e) for e in elevation_range)
    if not -90.0 <= lo <= hi <= 90.0:
        raise ValueError(f"elevation_range must satisfy -90 <= lo <= hi <= 90, got {elevation_range}")
    lo, hi = max(lo, -89.0), min(hi, 89.0)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    s = rng.uniform(np.sin(np.radians(lo)), np.sin(np.radians(hi)), size=n)
    az = rng.uniform(0.0, 2.0 * np.pi, size=n)
    c = np.sqrt(1.0 - s**2)
    return distance * np.stack([c * np.sin(az), s, c * np.cos(az)], axis=1)


def random_views(
    n: int,
    seed: int | np.random.Generator,
    elevation_range: tuple[float, float] = DEFAULT_ELEVATION_RANGE,
    distance: float = CAMERA_DISTANCE,
) -> np.ndarray:
    """(n, 4, 4) world-to-camera matrices of seeded random views looking at the origin."""
    pos = random_view_positions(n, seed, elevation_range, distance)
    return np.stack([look_at(p) for p in pos]) if n else np.zeros((0, 4, 4))


def camera_centers(extrinsics: np.ndarray) -> np.ndarray:
    """(..., 3) camera centres in the world frame of (..., 4, 4) world-to-camera matrices."""
    E = np.asarray(extrinsics, dtype=np.float64)
    R = E[..., :3, :3]
    t = E[..., :3, 3]
    return -np.einsum("...ji,...j->...i", R, t)


def camera_to_world(extrinsic: np.ndarray) -> np.ndarray:
    """(4, 4) camera-to-world matrix ``[R^T | -R^T t]``, the inverse of a world-to-camera ``[R | t]``."""
    E = np.asarray(extrinsic, dtype=np.float64)
    R, t = E[:3, :3], E[:3, 3]
    return extrinsic_matrix(R.T, -R.T @ t)


def to_camera(points: np.ndarray, extrinsics: np.ndarray) -> np.ndarray:
    """Object-frame points (N, 3) to camera frame: (V, N, 3) for (V, 4, 4) extrinsics, (N, 3) for (4, 4)."""
    p = np.asarray(points, dtype=np.float64)
    E = np.asarray(extrinsics, dtype=np.float64)
    if E.ndim == 2:
        return p @ E[:3, :3].T + E[:3, 3]
    return np.einsum("vij,nj->vni", E[:, :3, :3], p) + E[:, None, :3, 3]


def project(points: np.ndarray, K: np.ndarray, extrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project object-frame points.

    Args:
        points: (N, 3) object frame.
        K: (3, 3) intrinsics.
        extrinsics: (4, 4) or (V, 4, 4) world-to-camera.

    Returns:
        uv: (N, 2) or (V, N, 2) continuous pixel coordinates (pixel ``floor(uv)``),
        z: (N,) or (V, N) camera-space depth. Points with z <= 0 give inf/nan uv.
    """
    cam = to_camera(points, extrinsics)
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * cam[..., 0] / z + K[0, 1] * cam[..., 1] / z + K[0, 2]
        v = K[1, 1] * cam[..., 1] / z + K[1, 2]
    return np.stack([u, v], axis=-1), z


def unproject(uv: np.ndarray, z: np.ndarray, K: np.ndarray, extrinsics: np.ndarray) -> np.ndarray:
    """Inverse of :func:`project`: pixel coordinates (..., 2) and depth (...) to object-frame (..., 3).

    ``extrinsics`` is (4, 4), or (V, 4, 4) when ``uv`` is (V, N, 2) and ``z`` is (V, N).
    """
    uv = np.asarray(uv, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    E = np.asarray(extrinsics, dtype=np.float64)
    x, y = image_to_plane(K, uv[..., 0], uv[..., 1])
    cam = np.stack([x * z, y * z, z], axis=-1)
    R = E[..., :3, :3]
    t = E[..., :3, 3]
    if E.ndim == 2:
        return (cam - t) @ R
    return np.einsum("vni,vij->vnj", cam - t[:, None, :], R)


def image_to_plane(K: np.ndarray, u, v) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` with ``K^-1 [u, v, 1] = [x, y, 1]``: the point of the camera plane z = 1 that
    continuous pixel coordinates ``(u, v)`` show (a pixel's centre: ``(col + 0.5, row + 0.5)``)."""
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return x, y


def pixel_centers(height: int, width: int) -> np.ndarray:
    """(H, W, 2) float64 pixel centres ``(u + 0.5, v + 0.5)``; [..., 0] is u (column)."""
    v, u = np.mgrid[0:height, 0:width]
    return np.stack([u + 0.5, v + 0.5], axis=-1).astype(np.float64)


def pixel_rays(extrinsic: np.ndarray, K: np.ndarray, height: int, width: int, stride: int = 1
               ) -> tuple[np.ndarray, np.ndarray]:
    """Rays through the pixel centres of one view (every ``stride``-th row and column).

    Returns:
        origin: (3,) float64 camera centre, object frame;
        directions: (H * W, 3) float64 unit directions ``R^T K^-1 [u+0.5, v+0.5, 1]``
        (normalised), row-major over (v, u).
    """
    v, u = np.mgrid[0:height:stride, 0:width:stride]
    return pixel_rays_at(extrinsic, K, v.ravel(), u.ravel())


def pixel_rays_at(extrinsic: np.ndarray, K: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                  views: np.ndarray | None = None, offsets: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Rays through the centres of the pixels ``(rows[i], cols[i])``.

    ``offsets`` (N, 2) (x, y) in [0, 1): rays through those points of each pixel instead of
    its centre (0.5, 0.5); the supersampled rays of the fixed views' coverage rule.

    ``extrinsic`` is one view's (4, 4), or (N, 4, 4), one per pixel; or, with ``views``
    (N,) indices, (V, 4, 4) and pixel i is in view ``views[i]`` (the same rays as
    ``extrinsic[views]``, without building the (N, 4, 4) stack).

    Returns:
        origin: (3,) float64 camera centre, object frame (or (N, 3) for per-pixel extrinsics);
        directions: (N, 3) float64 unit vectors.
    """
    E = np.asarray(extrinsic, dtype=np.float64)
    R = E[..., :3, :3]
    K = np.asarray(K, dtype=np.float64)
    ox, oy = (0.5, 0.5) if offsets is None else (np.asarray(offsets)[:, 0], np.asarray(offsets)[:, 1])
    x, y = image_to_plane(K, np.asarray(cols) + ox, np.asarray(rows) + oy)
    if views is None:
        def r(a, b):
            return R[..., a, b]
    else:
        views = np.asarray(views, dtype=np.int64)

        def r(a, b):
            return R[:, a, b][views]
    # R^T [x, y, 1] = x R[0] + y R[1] + R[2], written out (much faster than an (N, 3) matmul)
    d = np.empty((len(x), 3))
    for j in range(3):
        d[:, j] = x * r(0, j) + y * r(1, j) + r(2, j)
    d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
    origin = camera_centers(E)
    return (origin if views is None else origin[views]), d


def depth_to_points(depth: np.ndarray, K: np.ndarray, extrinsics: np.ndarray):
    """Back-project non-zero depth pixels through their centres.

    Args:
        depth: (H, W) with (4, 4) extrinsics, or (V, H, W) with (V, 4, 4).

    Returns:
        points: (M, 3) float64 object frame, and ``pix``: (M, 3) int64 ``(view, v, u)``
        (view is 0 for a single map), in row-major order of the maps.
    """
    depth = np.asarray(depth)
    E = np.asarray(extrinsics, dtype=np.float64)
    single = depth.ndim == 2
    if single:
        depth = depth[None]
        E = E[None]
    if E.shape != (depth.shape[0], 4, 4):
        raise ValueError(f"depth {depth.shape} needs extrinsics ({depth.shape[0]}, 4, 4), got {E.shape}")
    view, v, u = np.nonzero(depth > 0)
    z = depth[view, v, u].astype(np.float64)
    x, y = image_to_plane(K, u + 0.5, v + 0.5)
    cam = np.stack([x * z, y * z, z], axis=-1)
    # X = R^T (c - t), one matrix product per view (the pixels come sorted by view)
    pts = np.empty_like(cam)
    bounds = np.searchsorted(view, np.arange(len(E) + 1))
    for k in range(len(E)):
        a, b = bounds[k], bounds[k + 1]
        pts[a:b] = (cam[a:b] - E[k, :3, 3]) @ E[k, :3, :3]
    return pts, np.stack([view, v, u], axis=1).astype(np.int64)


def coord_image(depth: np.ndarray, K: np.ndarray, extrinsic: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 object coordinates of a depth map's pixels (0 where depth is 0)."""
    H, W = depth.shape
    out = np.zeros((H, W, 3), dtype=np.float32)
    pts, pix = depth_to_points(depth, K, extrinsic)
    out[pix[:, 1], pix[:, 2]] = pts
    return out
