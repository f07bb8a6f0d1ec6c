"""Torch camera geometry and the joint projection of a coloured partial cloud.

The torch twins of :func:`common.camera.project` / :func:`common.camera.unproject`
(same convention: OpenCV axes, world-to-camera ``[R | t]``, pixel ``floor(uv)``,
depth = camera z) and the pseudo-renderer of :mod:`common.projection`, batched
and device-agnostic:

* :func:`joint_texture_shape_mapping`: predicted object-coordinate image + input
  RGB + mask -> the partial coloured cloud ``P_dt`` (one point per masked pixel).
* :func:`joint_projection`: ``P_dt`` -> depth, texture and point index in V
  (normally the 8 fixed) views with the U x U sub-pixel rule and a true z-test.
* :func:`u_option`: ``--U``, the sub-pixel buffer size, as the options of ``stage2`` and
  ``evaluate`` declare it (at most :data:`MAX_U`).

:func:`joint_projection` computes in float64 exactly as the numpy reference does,
so its depth (float32) and index maps equal ``datagen.groundtruth.project_points``
bit for bit (``tests/recon/test_geometry.py``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import torch

from common.options import option
from common.projection import NEAR

log = logging.getLogger(__name__)

#: Key of an empty pixel in the packed (depth bits << 32 | point index) buffer.
EMPTY_KEY = torch.iinfo(torch.int64).max
#: Largest sub-pixel buffer size U the commands accept (the buffer's memory grows with U**2; the paper uses 5).
MAX_U = 16


def u_option():
    """``--U`` of an options dataclass: the sub-pixel buffer size of the joint projection."""
    return option(5, help="sub-pixel buffer size of the joint projection", unit="sub-pixels per side",
                  range=(1, MAX_U))


def _as_tensor(x, dtype=None, device=None) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device=device if device is not None else x.device, dtype=dtype or x.dtype)
    return torch.as_tensor(x, dtype=dtype, device=device)


def _check_K(K: torch.Tensor) -> None:
    if K.shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {tuple(K.shape)}")


def _check_E(E: torch.Tensor) -> None:
    if E.shape[-2:] != (4, 4) or E.ndim not in (2, 3):
        raise ValueError(f"extrinsics must be (4, 4) or (V, 4, 4), got {tuple(E.shape)}")


def to_camera(points: torch.Tensor, extrinsics: torch.Tensor) -> torch.Tensor:
    """Object-frame points (..., N, 3) to the camera frame.

    Returns (..., V, N, 3) for (V, 4, 4) extrinsics, (..., N, 3) for (4, 4);
    computed in the dtype of ``points`` (the extrinsics are cast to it).
    """
    E = _as_tensor(extrinsics, dtype=points.dtype, device=points.device)
    _check_E(E)
    if points.shape[-1] != 3:
        raise ValueError(f"points must be (..., N, 3), got {tuple(points.shape)}")
    R, t = E[..., :3, :3], E[..., :3, 3]
    if E.ndim == 2:
        return points @ R.T + t
    return torch.einsum("vij,...nj->...vni", R, points) + t[:, None, :]


def project(points: torch.Tensor, K, extrinsics) -> tuple[torch.Tensor, torch.Tensor]:
    """Project object-frame points, as :func:`common.camera.project`.

    Args:
        points: (..., N, 3) float tensor, object frame.
        K: (3, 3) intrinsics. extrinsics: (4, 4) or (V, 4, 4) world-to-camera.

    Returns:
        uv: (..., V, N, 2) (or (..., N, 2) for one (4, 4) extrinsic) continuous pixel
        coordinates, the pixel is ``floor(uv)``; z: (..., V, N) camera depth.
        Computed in the dtype of ``points``; points with z <= 0 give inf/nan uv.
    """
    points = _as_tensor(points)
    if not points.is_floating_point():
        points = points.double()
    K = _as_tensor(K, dtype=points.dtype, device=points.device)
    _check_K(K)
    cam = to_camera(points, extrinsics)
    z = cam[..., 2]
    u = K[0, 0] * cam[..., 0] / z + K[0, 1] * cam[..., 1] / z + K[0, 2]
    v = K[1, 1] * cam[..., 1] / z + K[1, 2]
    return torch.stack([u, v], dim=-1), z


def unproject(uv: torch.Tensor, z: torch.Tensor, K, extrinsics) -> torch.Tensor:
    """Inverse of :func:`project`: pixel coordinates (..., 2) and depth (...) to object frame (..., 3).

    ``extrinsics`` is (4, 4), or (V, 4, 4) when ``uv`` is (..., V, N, 2) and ``z`` is
    (..., V, N). Computed in the dtype of ``uv``.
    """
    uv = _as_tensor(uv)
    if not uv.is_floating_point():
        uv = uv.double()
    z = _as_tensor(z, dtype=uv.dtype, device=uv.device)
    K = _as_tensor(K, dtype=uv.dtype, device=uv.device)
    E = _as_tensor(extrinsics, dtype=uv.dtype, device=uv.device)
    _check_K(K)
    _check_E(E)
    if uv.shape[-1] != 2 or uv.shape[:-1] != z.shape:
        raise ValueError(f"uv (..., 2) and z (...) disagree: {tuple(uv.shape)} vs {tuple(z.shape)}")
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    cam = torch.stack([x * z, y * z, z], dim=-1)
    R, t = E[..., :3, :3], E[..., :3, 3]
    if E.ndim == 2:
        return (cam - t) @ R
    return torch.einsum("...vni,vij->...vnj", cam - t[:, None, :], R)


def camera_coords_f64(points: torch.Tensor, extrinsics: torch.Tensor) -> torch.Tensor:
    """(M, 3) object-frame points to (V, M, 3) float64 camera coordinates, bit-equal to numpy.

    :func:`common.camera.to_camera` uses ``np.einsum("vij,nj->vni")``, whose kernel
    sums the three products as ``(r0 x + r2 z) + r1 y``; this function spells out the
    same order with elementwise ops (no fused multiply-add on CPU or GPU), so the
    sub-pixel floors, and hence the projection, agree exactly with the numpy reference
    even for points on pixel boundaries. ``tests/recon/test_geometry.py`` checks it.
    """
    p = points.to(torch.float64)
    E = extrinsics.to(device=p.device, dtype=torch.float64)
    R = E[:, None, :3, :3]  # (V, 1, 3, 3)
    t = E[:, None, :3, 3]  # (V, 1, 3)
    x, y, z = (p[None, :, None, j] for j in range(3))  # (1, M, 1)
    return (R[..., 0] * x + R[..., 2] * z) + R[..., 1] * y + t


def _colors_uint8(c: torch.Tensor) -> torch.Tensor:
    """Colours to uint8: uint8 kept, floats in [0, 1] rounded from ``255 c``."""
    if c.dtype == torch.uint8:
        return c
    if not c.is_floating_point():
        raise ValueError(f"colors must be uint8 or float in [0, 1], got {c.dtype}")
    return (c.clamp(0, 1) * 255.0).round().to(torch.uint8)


def _pad(points, colors, valid):
    """Points/colours as padded (B, N, 3) tensors with a (B, N) bool valid mask."""
    if isinstance(points, torch.Tensor):
        if points.ndim == 2:
            points = points[None]
            colors = None if colors is None else _as_tensor(colors)[None]
            valid = None if valid is None else _as_tensor(valid)[None]
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must be (B, N, 3), (N, 3) or a list of (N_i, 3), got {tuple(points.shape)}")
        B, N = points.shape[:2]
        if valid is None:
            valid = torch.ones(B, N, dtype=torch.bool, device=points.device)
        valid = _as_tensor(valid, device=points.device)
        if valid.shape != (B, N) or valid.dtype != torch.bool:
            raise ValueError(f"valid must be a ({B}, {N}) bool tensor, got {tuple(valid.shape)} {valid.dtype}")
        if colors is not None:
            colors = _as_tensor(colors, device=points.device)
            if colors.shape != points.shape:
                raise ValueError(f"colors must match points {tuple(points.shape)}, got {tuple(colors.shape)}")
        return points, colors, valid
    if not isinstance(points, Sequence):
        raise ValueError("points must be a tensor or a list of (N_i, 3) tensors")
    if valid is not None:
        raise ValueError("valid is only used with padded (B, N, 3) points")
    B = len(points)
    if colors is not None and len(colors) != B:
        raise ValueError(f"{B} point sets but {len(colors)} colour sets")
    pts = [_as_tensor(p) for p in points]
    for i, p in enumerate(pts):
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points[{i}] must be (N, 3), got {tuple(p.shape)}")
    N = max((p.shape[0] for p in pts), default=0)
    device = pts[0].device if pts else torch.device("cpu")
    dtype = pts[0].dtype if pts else torch.float32
    out = torch.zeros(B, N, 3, dtype=dtype, device=device)
    vmask = torch.zeros(B, N, dtype=torch.bool, device=device)
    cols = None
    if colors is not None:
        cl = [_colors_uint8(_as_tensor(c, device=device)) for c in colors]
        cols = torch.zeros(B, N, 3, dtype=torch.uint8, device=device)
    for i, p in enumerate(pts):
        out[i, : p.shape[0]] = p.to(device=device, dtype=dtype)
        vmask[i, : p.shape[0]] = True
        if cols is not None:
            if cl[i].shape != p.shape:
                raise ValueError(f"colors[{i}] must match points[{i}] {tuple(p.shape)}, got {tuple(cl[i].shape)}")
            cols[i, : p.shape[0]] = cl[i]
    return out, cols, vmask


def joint_projection(points, colors, K, extrinsics, height: int, width: int, U: int = 5, valid=None):
    """Project coloured point sets into V views with the U x U buffer and a true z-test.

    The rule of :func:`datagen.groundtruth.project_points`: point i lands in sub-pixel
    ``(floor(U u), floor(U v))``, its pixel is that sub-pixel // U, the nearest point
    (smallest float32 camera z) of a pixel wins and ties go to the lowest point index.
    Implemented as one ``scatter_reduce(amin)`` over a packed int64 key
    ``(float32 depth bits << 32) | point index`` (positive float32 bits are below 2**31
    and order like the depths, so the key fits int64 and its min is the winner).
    Camera coordinates are computed in float64 as in the numpy reference.

    Args:
        points: (B, N, 3) or (N, 3) float tensor, or a list of B (N_i, 3) tensors;
            object frame.
        colors: same layout, (…, 3) uint8, or float in [0, 1] (rounded from 255 c);
            None for depth/index only (texture is then None).
        K: (3, 3) intrinsics. extrinsics: (V, 4, 4) world-to-camera (the 8 fixed views).
        height, width: image size in pixels. U: sub-pixels per pixel side (positive int).
        valid: (B, N) bool, points to use (padded layout only); default all.

    Returns:
        depth: (B, V, H, W) float32 camera z, 0 where empty.
        texture: (B, V, H, W, 3) uint8, 0 where empty (None without colours).
        index: (B, V, H, W) int64 index of the winning point within its set, -1 where empty.
        All on the device of ``points``.
    """
    if int(U) != U or U < 1:
        raise ValueError(f"U must be a positive integer, got {U}")
    U = int(U)
    height, width = int(height), int(width)
    if height <= 0 or width <= 0:
        raise ValueError(f"image size must be positive, got {height} x {width}")
    pts, cols, valid = _pad(points, colors, valid)
    if cols is not None:
        cols = _colors_uint8(cols)
    device = pts.device
    B, N = pts.shape[:2]
    if N >= 2**32:
        raise ValueError("at most 2**32 - 1 points per set")
    E = _as_tensor(extrinsics, dtype=torch.float64, device=device)
    if E.ndim != 3 or E.shape[1:] != (4, 4):
        raise ValueError(f"extrinsics must be (V, 4, 4), got {tuple(E.shape)}")
    Kd = _as_tensor(K, dtype=torch.float64, device="cpu")
    _check_K(Kd)
    k00, k01, k02, k11, k12 = (float(Kd[0, 0]), float(Kd[0, 1]), float(Kd[0, 2]), float(Kd[1, 1]), float(Kd[1, 2]))
    V = E.shape[0]
    npix = V * height * width

    bi, pi = valid.nonzero(as_tuple=True)  # (M,) selected points
    p = pts[bi, pi].to(torch.float64)
    cam = camera_coords_f64(p, E)  # (V, M, 3)
    z = cam[..., 2]
    ok = z > NEAR
    zs = torch.where(ok, z, torch.ones_like(z))
    y = cam[..., 1] / zs
    u = k00 * cam[..., 0] / zs + k01 * y + k02
    v = k11 * y + k12
    su = torch.floor(U * u)
    sv = torch.floor(U * v)
    ok &= (su >= 0) & (su < U * width) & (sv >= 0) & (sv < U * height)
    vi, mi = ok.nonzero(as_tuple=True)
    px = su[vi, mi].to(torch.int64) // U
    py = sv[vi, mi].to(torch.int64) // U
    b = bi[mi]
    lin = ((b * V + vi) * height + py) * width + px
    bits = z[vi, mi].to(torch.float32).view(torch.int32).to(torch.int64)
    key = (bits << 32) | pi[mi]

    buf = torch.full((B * npix,), EMPTY_KEY, dtype=torch.int64, device=device)
    buf.scatter_reduce_(0, lin, key, reduce="amin", include_self=True)
    filled = buf != EMPTY_KEY
    index = torch.where(filled, buf & 0xFFFFFFFF, torch.full_like(buf, -1))
    depth = torch.where(filled, buf >> 32, torch.zeros_like(buf)).to(torch.int32).view(torch.float32)
    texture = None
    if cols is not None:
        texture = torch.zeros(B * npix, 3, dtype=torch.uint8, device=device)
        fi = filled.nonzero(as_tuple=True)[0]
        texture[fi] = cols[fi // npix, index[fi]]
        texture = texture.reshape(B, V, height, width, 3)
    return depth.reshape(B, V, height, width), texture, index.reshape(B, V, height, width)


def joint_texture_shape_mapping(coord: torch.Tensor, rgb: torch.Tensor, mask: torch.Tensor):
    """The partial coloured cloud P_dt: one point per masked pixel of the input view.

    Pixel (v, u) of image b becomes point ``v * W + u`` of set b, at the predicted
    object-frame xyz ``coord[b, :, v, u]`` with the input colour ``rgb[b, :, v, u]``.

    Args:
        coord: (B, 3, H, W) float predicted object coordinates (raw xyz, object frame).
        rgb: (B, 3, H, W) uint8, or float in [0, 1].
        mask: (B, H, W) bool, pixels that become points (the input silhouette).

    Returns:
        points: (B, H*W, 3) in the dtype of ``coord``; colors: (B, H*W, 3) uint8;
        valid: (B, H*W) bool (= the flattened mask). Feed them to :func:`joint_projection`.
    """
    if coord.ndim != 4 or coord.shape[1] != 3:
        raise ValueError(f"coord must be (B, 3, H, W), got {tuple(coord.shape)}")
    B, _, H, W = coord.shape
    rgb = _as_tensor(rgb, device=coord.device)
    mask = _as_tensor(mask, device=coord.device)
    if rgb.shape != coord.shape:
        raise ValueError(f"rgb must be {tuple(coord.shape)}, got {tuple(rgb.shape)}")
    if mask.shape != (B, H, W) or mask.dtype != torch.bool:
        raise ValueError(f"mask must be a ({B}, {H}, {W}) bool tensor, got {tuple(mask.shape)} {mask.dtype}")
    points = coord.permute(0, 2, 3, 1).reshape(B, H * W, 3)
    colors = _colors_uint8(rgb.permute(0, 2, 3, 1).reshape(B, H * W, 3))
    return points, colors, mask.reshape(B, H * W)
