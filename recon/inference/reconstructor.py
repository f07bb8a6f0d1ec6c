"""The whole method on input images: RGB + silhouette -> object coordinates ->
partial views -> completed views -> fused coloured point clouds.

Steps of :meth:`Reconstructor.reconstruct_batch` (paper, Fig. 2):

1. the 2D-3D net (``coord`` run) predicts the object coordinates of every pixel
   of the input image; the silhouette keeps the object pixels: the partial
   shape ``P_d`` (:func:`recon.ops.fusion.partial_from_coords`), coloured by the
   input image (``P_dt``);
2. the joint texture-shape mapping and the joint projection (U = 5,
   :mod:`recon.ops.geometry`) render ``P_dt`` into the 8 fixed views:
   ``part_depth`` / ``part_texture``;
3. MDCN completes the depth views (``mdcn_depth``) and MTDCN the depth and
   texture views (``mtdcn_depth``, ``mtdcn_texture``); outputs are decoded with
   :mod:`recon.data.encoding` (depth valid where the encoding exceeds its threshold);
4. joint fusion (:func:`recon.ops.fusion.fuse`) with the filters of the
   :class:`~recon.ops.fusion.FusionConfig`: ``S_d`` (MDCN depth, geometry only),
   ``S_dt`` (MTDCN depth and texture), ``S_d+t`` (MDCN geometry, MTDCN colour).

Steps 1 and 2 are :func:`predict_coords` and :func:`partial_views`: the one path
from images to partial views, which ``recon stage2`` (the completion nets'
training data), ``recon evaluate`` and ``recon predict`` all take.

The nets run in eval mode (BatchNorm with running statistics, no dropout).
The authors' code ran its test pass in train mode (batch statistics); we do not.

Fusion filter sizes are in object units and the paper's values are for
256 x 256 views. :func:`fusion_for_resolution` rescales them to the views'
resolution (on by default in :class:`Reconstructor`): the radius-filter
radius and the depth-consistency tolerance scale with the pixel footprint
(``256 / W``), the point-count limits with the pixel count (``(W / 256)**2``).
At 256 x 256 the config is used unchanged.

:func:`render_cloud` draws a coloured point cloud from a viewpoint (point
projection with a small z-tested splat) for figures.
"""

from __future__ import annotations

import dataclasses
import logging
import os

import numpy as np
import torch

from common import camera, pointview
from common.errors import InputError

from recon.data import encoding
from recon.ops import fusion, geometry
from recon.device import resolve_device
from recon.ops.fusion import FusionConfig
from recon.train.runs import check_run, load_run

log = logging.getLogger(__name__)

#: Resolution the paper's fusion parameters are given for.
REFERENCE_RESOLUTION = 256
#: Colour (rgb in [0, 1]) of points without texture (``S_d``).
GREY = pointview.GREY
#: Kinds of runs the method uses.
RUN_KINDS = ("coord", "mdcn", "mtdcn")
#: Names of the clouds in a reconstruction, in the order of the paper's tables.
METHODS = ("S_dt", "S_d+t", "S_d", "P_d")


# ----------------------------------------------------------------------------
# runs


def run_resolution(meta: dict) -> tuple[int, int] | None:
    """(H, W) the net of a run was trained at, or None when its meta does not say.

    Read from ``meta["resolution"]`` when present, else from the ``resolution``
    attribute of the shards of the run's data folder (``meta["data"]``) if that
    folder still exists.
    """
    res = meta.get("resolution")
    if res is None:
        data = meta.get("data")
        if isinstance(data, str) and os.path.isdir(data):
            try:
                from recon.data.index import BuildIndex

                res = BuildIndex(data).attrs.get("resolution")
            except Exception as e:  # a moved or damaged data folder only loses the check
                log.debug("resolution of %s unknown: %s", data, e)
                res = None
    if res is None:
        return None
    if np.ndim(res) == 0:
        return int(res), int(res)
    res = [int(r) for r in np.ravel(res)]
    return (res[0], res[1]) if len(res) >= 2 else (res[0], res[0])


def fusion_for_resolution(config: FusionConfig, width: int, reference: int = REFERENCE_RESOLUTION) -> FusionConfig:
    """A copy of ``config`` with its sizes rescaled from ``reference`` to ``width`` pixels.

    ``radius_radius`` and ``vote_depth_tolerance`` scale with the pixel footprint
    (``reference / width``); ``vote_fallback_min_points`` and ``radius_min_points``
    with the pixel count (``(width / reference)**2``, rounded, at least 1).
    ``width == reference`` returns an equal copy.
    """
    if width <= 0:
        raise ValueError(f"width must be positive, got {width}")
    s = reference / float(width)
    a = (width / float(reference)) ** 2
    return dataclasses.replace(
        config,
        radius_radius=config.radius_radius * s,
        vote_depth_tolerance=config.vote_depth_tolerance * s,
        vote_fallback_min_points=max(1, int(round(config.vote_fallback_min_points * a))),
        radius_min_points=max(1, int(round(config.radius_min_points * a))),
    )


@torch.no_grad()
def predict_coords(net, rgb, device="cpu") -> np.ndarray:
    """The 2D-3D net on images: (B, H, W, 3) uint8 -> (B, H, W, 3) float32 predicted object
    coordinates of every pixel (the net runs on ``device``)."""
    x = torch.from_numpy(np.ascontiguousarray(rgb)).to(device).permute(0, 3, 1, 2)
    y = net(encoding.encode_rgb(x))
    if y.shape != x.shape:
        raise ValueError(f"the 2D-3D net returned {tuple(y.shape)}, expected {tuple(x.shape)}")
    return y.float().permute(0, 2, 3, 1).cpu().numpy()


@torch.no_grad()
def partial_views(coord, rgb, mask, K, extrinsics, U: int = 5, device="cpu"):
    """The coloured partial clouds of input images in the fixed views: the joint texture-shape
    mapping and the joint projection (:mod:`recon.ops.geometry`), on ``device``.

    Args:
        coord: (B, H, W, 3) float object coordinates (only the ``mask`` pixels are read).
        rgb: (B, H, W, 3) uint8. mask: (B, H, W) bool.
        K: (3, 3) intrinsics. extrinsics: (V, 4, 4) world-to-camera. U: sub-pixel buffer size.
    Returns:
        part_depth (B, V, H, W) float32 camera z (0 empty), part_texture (B, V, H, W, 3) uint8.
    """
    H, W = np.shape(mask)[1:]
    c = torch.from_numpy(np.ascontiguousarray(coord, dtype=np.float32)).to(device).permute(0, 3, 1, 2)
    r = torch.from_numpy(np.ascontiguousarray(rgb)).to(device).permute(0, 3, 1, 2)
    m = torch.from_numpy(np.ascontiguousarray(mask, dtype=bool)).to(device)
    pts, cols, valid = geometry.joint_texture_shape_mapping(c, r, m)
    depth, tex, _ = geometry.joint_projection(pts, cols, K, extrinsics, H, W, U=U, valid=valid)
    return depth.cpu().numpy(), tex.cpu().numpy()


def _decode(net, y: torch.Tensor, channel: int) -> torch.Tensor:
    """Camera z from a completion net's output ``y`` (B, V, C, H, W): channel ``channel``
    holds the depth encoding; a mask-head net's last channel says which pixels are object."""
    if getattr(net, "mask_head", False):
        return encoding.decode_with_mask(y[:, :, channel], y[:, :, -1])
    return encoding.decode_depth(y[:, :, channel])


def _grey(points: np.ndarray) -> np.ndarray:
    """(M, 3) xyz -> (M, 6) with the constant :data:`GREY` colour."""
    out = np.empty((points.shape[0], 6), dtype=np.float32)
    out[:, :3] = points[:, :3]
    out[:, 3:] = GREY
    return out


def oracle(view_depth, view_texture, K=None, extrinsics=None, config: FusionConfig | None = None) -> np.ndarray:
    """Fuse ground-truth views into a cloud: the method's ceiling (perfect completion nets).

    Args:
        view_depth: (8, H, W) float32 camera z, 0 = empty. view_texture: (8, H, W, 3) uint8.
        K: (3, 3); default f = 1.875 W. extrinsics: (8, 4, 4); default the 8 fixed views.
        config: fusion filters, used as given (see :func:`fusion_for_resolution`);
            default the paper's.

    Returns:
        (M, 6) float32: object-frame xyz, rgb in [0, 1].
    """
    depth = np.asarray(view_depth, dtype=np.float32)
    return fusion.fuse(depth, view_texture, K, extrinsics, config, texture_valid=depth > 0).astype(np.float32)


# ----------------------------------------------------------------------------
# the reconstructor


class Reconstructor:
    """The trained nets of the method and the fusion settings.

    Args:
        coord_run, mdcn_run, mtdcn_run: run folders (``model.ckpt`` inside) of the
            2D-3D net, MDCN and MTDCN; any may be None (the clouds that need it are
            then left out of the results; without ``coord_run`` only :meth:`oracle`
            and reconstructions from given coordinates work).
        device: ``"cpu"``, ``"cuda"``, ``"auto"`` or a torch device.
        fusion: :class:`~recon.ops.fusion.FusionConfig` at the reference resolution 256 (default: a new
            ``FusionConfig()``).
        U: sub-pixel buffer of the joint projection (paper: 5).
        K: (3, 3) intrinsics; default ``common.camera.intrinsics(W, H)`` at the input size.
        extrinsics: (8, 4, 4) world-to-camera of the fixed views; default
            ``common.camera.fixed_views()``.
        scale_fusion: rescale the fusion sizes to the image resolution
            (:func:`fusion_for_resolution`); False: use ``fusion`` as given.

    Attributes:
        nets: kind -> module (eval mode). metas: kind -> checkpoint meta.
        runs: kind -> run folder (str). resolution: (H, W) the nets expect, or None.
    """

    def __init__(self, coord_run=None, mdcn_run=None, mtdcn_run=None, device="cpu",
                 fusion: FusionConfig | None = None, U: int = 5, K=None, extrinsics=None,
                 scale_fusion: bool = True):
        if int(U) != U or U < 1:
            raise ValueError(f"U must be a positive integer, got {U}")
        self.device = resolve_device(device)
        self.fusion = FusionConfig() if fusion is None else fusion
        self.U = int(U)
        self.scale_fusion = bool(scale_fusion)
        self.K = None if K is None else np.asarray(K, dtype=np.float64)
        if self.K is not None and self.K.shape != (3, 3):
            raise ValueError(f"K must be (3, 3), got {self.K.shape}")
        self.extrinsics = camera.fixed_views() if extrinsics is None else np.asarray(extrinsics, dtype=np.float64)
        if self.extrinsics.ndim != 3 or self.extrinsics.shape[1:] != (4, 4):
            raise ValueError(f"extrinsics must be (V, 4, 4), got {self.extrinsics.shape}")
        self.nets: dict[str, torch.nn.Module] = {}
        self.metas: dict[str, dict] = {}
        self.runs: dict[str, str] = {}
        given = {"coord": coord_run, "mdcn": mdcn_run, "mtdcn": mtdcn_run}
        for kind in RUN_KINDS:
            if given[kind] is not None:
                check_run(given[kind])
        for kind, run in given.items():
            if run is None:
                continue
            model, meta = load_run(run, self.device, kind=kind)
            self.nets[kind], self.metas[kind], self.runs[kind] = model, meta, str(run)
        self.resolution = None
        for kind, meta in self.metas.items():
            res = run_resolution(meta)
            if res is None:
                continue
            if self.resolution is not None and res != self.resolution:
                raise InputError(self.runs[kind], f"runs disagree on the resolution: this one is {res[0]}x{res[1]}, "
                                                  f"others {self.resolution[0]}x{self.resolution[1]}")
            self.resolution = res
        for kind in ("mdcn", "mtdcn"):
            if kind in self.nets and self.nets[kind].views != self.extrinsics.shape[0]:
                raise InputError(self.runs[kind], f"the {kind} net takes {self.nets[kind].views} views, "
                                                  f"but {self.extrinsics.shape[0]} fixed views are given")

    @classmethod
    def from_runs(cls, runs, **kwargs) -> Reconstructor:
        """A reconstructor from a list of run folders; each one's kind is read from its meta.

        Raises :class:`InputError` for a missing run or two runs of the same kind.
        """
        from recon.train import checkpoint as ck

        by_kind: dict[str, str] = {}
        for run in runs:
            path = check_run(run)
            _, meta = ck.load_checkpoint(path)
            kind = meta.get("kind")
            if kind not in RUN_KINDS:
                raise InputError(run, f"unknown net kind {kind!r} in its model.ckpt")
            if kind in by_kind:
                raise InputError(run, f"a second {kind} run (the first: {by_kind[kind]})")
            by_kind[kind] = str(run)
        return cls(coord_run=by_kind.get("coord"), mdcn_run=by_kind.get("mdcn"),
                   mtdcn_run=by_kind.get("mtdcn"), **kwargs)

    @property
    def methods(self) -> list[str]:
        """Names of the clouds :meth:`reconstruct` returns, in :data:`METHODS` order."""
        have = set(self.nets)
        out = []
        if {"coord", "mtdcn"} <= have:
            out.append("S_dt")
        if {"coord", "mdcn", "mtdcn"} <= have:
            out.append("S_d+t")
        if {"coord", "mdcn"} <= have:
            out.append("S_d")
        if "coord" in have:
            out.append("P_d")
        return out

    def fusion_config(self, width: int) -> FusionConfig:
        """The fusion config used for views ``width`` pixels wide."""
        return fusion_for_resolution(self.fusion, width) if self.scale_fusion else self.fusion

    def intrinsics(self, height: int, width: int) -> np.ndarray:
        return camera.intrinsics(width, height) if self.K is None else self.K

    def _check_inputs(self, rgb, mask):
        rgb = np.asarray(rgb)
        mask = np.asarray(mask)
        if rgb.ndim != 4 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
            raise InputError("rgb", f"must be (B, H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if mask.shape != rgb.shape[:3]:
            raise InputError("mask", f"must be {rgb.shape[:3]} bool, got {mask.shape}")
        if mask.dtype != bool:
            raise InputError("mask", f"must be bool, got {mask.dtype}")
        H, W = rgb.shape[1:3]
        if self.resolution is not None and (H, W) != self.resolution:
            raise InputError("rgb", f"images are {W}x{H} pixels, the nets expect "
                                    f"{self.resolution[1]}x{self.resolution[0]}")
        for kind, meta in self.metas.items():
            n_down = int(meta.get("net", {}).get("n_down", 0))
            f = 2 ** n_down
            if H % f or W % f:
                raise InputError("rgb", f"images are {W}x{H} pixels; the {kind} net ({self.runs[kind]}) needs "
                                        f"sizes divisible by {f}")
        return rgb, mask

    def predict_coords(self, rgb) -> np.ndarray:
        """:func:`predict_coords` with this reconstructor's 2D-3D net."""
        if "coord" not in self.nets:
            raise InputError("runs", "no coord run given: cannot predict object coordinates")
        return predict_coords(self.nets["coord"], rgb, self.device)

    def partial_views(self, coord, rgb, mask):
        """:func:`partial_views` with this reconstructor's cameras and U."""
        H, W = np.shape(mask)[1:]
        return partial_views(coord, rgb, mask, self.intrinsics(H, W), self.extrinsics, self.U, self.device)

    @torch.no_grad()
    def complete(self, part_depth, part_texture) -> dict:
        """Run MDCN / MTDCN (those loaded) on partial views.

        Args:
            part_depth: (B, V, H, W) float32 camera z. part_texture: (B, V, H, W, 3) uint8.
        Returns:
            dict with ``mdcn_depth`` (B, V, H, W) float32 and ``mtdcn_depth`` (B, V, H, W)
            float32, ``mtdcn_texture`` (B, V, H, W, 3) uint8, for the nets present.
        """
        out = {}
        dev = self.device
        d = encoding.encode_depth(torch.from_numpy(np.ascontiguousarray(part_depth, dtype=np.float32)).to(dev))
        if "mdcn" in self.nets:
            y = self.nets["mdcn"](d[:, :, None]).float()
            out["mdcn_depth"] = _decode(self.nets["mdcn"], y, 0).cpu().numpy()
        if "mtdcn" in self.nets:
            t = torch.from_numpy(np.ascontiguousarray(part_texture)).to(dev).permute(0, 1, 4, 2, 3)
            x = torch.cat([encoding.encode_rgb(t), d[:, :, None]], dim=2)
            y = self.nets["mtdcn"](x).float()
            out["mtdcn_depth"] = _decode(self.nets["mtdcn"], y, 3).cpu().numpy()
            out["mtdcn_texture"] = encoding.decode_rgb(y[:, :, :3]).permute(0, 1, 3, 4, 2).cpu().numpy()
        return out

    def fuse(self, maps: dict, height: int, width: int) -> dict:
        """Fused clouds of one item's completed views (numpy, CPU).

        Args:
            maps: ``mdcn_depth`` (V, H, W) and/or ``mtdcn_depth`` (V, H, W), ``mtdcn_texture``
                (V, H, W, 3) uint8 of one item.
        Returns:
            dict with ``S_d``, ``S_dt``, ``S_d+t`` ((M, 6) float32 xyz + rgb in [0, 1],
            object frame) for the maps present. ``S_d`` is grey (:data:`GREY`) and has
            the geometry of ``S_d+t`` (the filters read the depth maps only).
        """
        cfg = self.fusion_config(width)
        K = self.intrinsics(height, width)
        E = self.extrinsics
        out = {}
        if "mtdcn_depth" in maps:
            out["S_dt"] = fusion.fuse(maps["mtdcn_depth"], maps["mtdcn_texture"], K, E, cfg).astype(np.float32)
        if "mdcn_depth" in maps:
            if "mtdcn_texture" in maps:
                sdt = fusion.fuse(maps["mdcn_depth"], maps["mtdcn_texture"], K, E, cfg,
                                  texture_valid=maps["mtdcn_depth"] > 0).astype(np.float32)
                out["S_d+t"] = sdt
                out["S_d"] = _grey(sdt)
            else:
                out["S_d"] = _grey(fusion.fuse(maps["mdcn_depth"], None, K, E, cfg))
        return out

    def reconstruct_batch(self, rgb, mask, coord=None) -> list[dict]:
        """The method on a batch of input images.

        Args:
            rgb: (B, H, W, 3) uint8 input images (the background as in training: black).
            mask: (B, H, W) bool object silhouettes.
            coord: optional (B, H, W, 3) float object coordinates to use instead of the
                2D-3D net's prediction (e.g. ground truth).

        Returns:
            B dicts, each with ``mask`` (H, W) bool; ``coord`` (H, W, 3) float32 object
            coordinates (0 off the mask); ``P_d`` (M, 6) float32 partial cloud
            (xyz + input rgb in [0, 1]); ``part_depth`` (V, H, W) float32 and
            ``part_texture`` (V, H, W, 3) uint8 (joint projection, U = ``self.U``);
            ``mdcn_depth`` / ``mtdcn_depth`` (V, H, W) float32 and ``mtdcn_texture``
            (V, H, W, 3) uint8 when those nets are loaded; and the fused clouds
            ``S_d``, ``S_dt``, ``S_d+t`` ((M, 6) float32) that the loaded nets allow.
        """
        rgb, mask = self._check_inputs(rgb, mask)
        B, H, W = mask.shape
        if coord is None:
            coord = self.predict_coords(rgb)
        else:
            coord = np.asarray(coord, dtype=np.float32)
            if coord.shape != rgb.shape:
                raise InputError("coord", f"must be {rgb.shape}, got {coord.shape}")
        coord = np.where(mask[..., None], coord, 0).astype(np.float32)
        part_depth, part_texture = self.partial_views(coord, rgb, mask)
        completed = self.complete(part_depth, part_texture)
        results = []
        for b in range(B):
            r = {"mask": mask[b], "coord": coord[b], "P_d": fusion.partial_from_coords(coord[b], mask[b], rgb[b]),
                 "part_depth": part_depth[b], "part_texture": part_texture[b]}
            for k, v in completed.items():
                r[k] = v[b]
            r.update(self.fuse(r, H, W))
            results.append(r)
        return results

    def reconstruct(self, rgb, mask, coord=None) -> dict:
        """One image: ``rgb`` (H, W, 3) uint8, ``mask`` (H, W) bool -> the dict of
        :meth:`reconstruct_batch` for it."""
        rgb = np.asarray(rgb)
        mask = np.asarray(mask)
        if rgb.ndim != 3 or mask.ndim != 2:
            raise InputError("rgb", f"rgb must be (H, W, 3) and mask (H, W), got {rgb.shape} and {mask.shape}")
        return self.reconstruct_batch(rgb[None], mask[None], None if coord is None else np.asarray(coord)[None])[0]

    def oracle(self, view_depth, view_texture) -> np.ndarray:
        """:func:`oracle` with this reconstructor's cameras and (rescaled) fusion config."""
        view_depth = np.asarray(view_depth, dtype=np.float32)
        H, W = view_depth.shape[1:]
        return oracle(view_depth, view_texture, self.intrinsics(H, W), self.extrinsics, self.fusion_config(W))


# ----------------------------------------------------------------------------
# pictures of clouds


def render_views(distance: float = camera.CAMERA_DISTANCE) -> np.ndarray:
    """(2, 4, 4) world-to-camera matrices of the two viewpoints used to show clouds:
    front-right-above and back-left-above (y up)."""
    eyes = np.array([[1.0, 0.7, 1.6], [-1.5, 0.6, -1.0]])
    eyes = eyes / np.linalg.norm(eyes, axis=1, keepdims=True) * distance
    return np.stack([camera.look_at(e) for e in eyes])


def render_cloud(points, extrinsic, res: int = 256, K=None, splat: int = 1, background=(255, 255, 255),
                 shade: bool = True) -> np.ndarray:
    """A picture of a coloured point cloud: :func:`common.pointview.render_points` with a
    disc splat of radius ``splat`` and, with ``shade``, depth shading.

    Args:
        points: (N, 6) float xyz (object frame) + rgb in [0, 1], or (N, 3) (drawn grey).
        extrinsic: (4, 4) world-to-camera, e.g. one of :func:`render_views`.
        res: image size in pixels. K: (3, 3); default ``common.camera.intrinsics(res)``.
        splat: splat radius in pixels (0: one pixel per point).
        background: uint8 colour of empty pixels.

    Returns:
        (res, res, 3) uint8 image.
    """
    return pointview.render_points(points, extrinsic, res, K, splat=splat, shade=shade, background=background)
