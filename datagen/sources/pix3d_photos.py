"""Pix3D photographs as input views: photo preparation and aligned ground truth.

Photo preparation (:func:`prepare_photo`, shared with ``recon predict``)
-----------------------------------------------------------------------
The photo is cropped to its mask's bounding box grown by ``margin`` of its
longer side on every side, padded to a square (outside the photo: black, mask
empty), and resized to the dataset's resolution (bicubic, antialiased); the mask
is resampled by the project's pixel-centre rule (an output pixel is object when
the photo pixel under its centre is: :func:`sample_mask`), the rule the
ground-truth silhouettes follow. Pixels outside the mask are black, as the renders'
background, unless the real background is kept. The crop is a similarity of
the image plane, so the camera stays a pinhole: ``K' = S K`` with ``S`` the
crop's scale and offset (:meth:`Crop.intrinsics`).

Aligned ground truth (:func:`photo_row`)
----------------------------------------
The object-coordinate image and depth of the photo's own view are made as those
of every input view (:func:`datagen.groundtruth.project_maps`: the dense point
projection, the edge pixels decided by the ray through their centres), with the
prepared photo's ``K'`` and ``E``; the photo's mask plays the part of the render's
alpha (it only adds edge pixels to cast through). The 8 fixed views, the stored
points and their ray-cast check are :func:`datagen.render.render_model`'s.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from common import camera
from common.errors import InputError
from ..shards.schema import MODEL_COLUMNS
from .pix3d import photo_extrinsic, photo_intrinsics, to_object_frame

#: Margin around the mask's bounding box, as a fraction of its longer side, on every side.
DEFAULT_MARGIN = 0.1
#: The object's nearest bounding-box corner must be at least this far in front of the camera
#: (object units of the normalised frame).
MIN_DEPTH = 1e-3
#: Background of a prepared photo: ``black`` (composited with the mask, as the renders) or ``keep``.
BACKGROUNDS = ("black", "keep")
#: GT point counts of the two Pix3D protocols: the paper's 1,024 and the supplementary's 40,000
#: (``points`` holds the catalogue's ``render.points``; ``points_1024`` the other).
SMALL_GT_POINTS = MODEL_COLUMNS["points_1024"].dims[1]


@dataclass(frozen=True)
class Crop:
    """A square crop of a photo: pixels ``[x0, x0 + side) x [y0, y0 + side)`` resized to ``size``."""

    x0: int
    y0: int
    side: int
    size: int

    @property
    def scale(self) -> float:
        return self.size / self.side

    def matrix(self) -> np.ndarray:
        """(3, 3) map of photo pixel coordinates to prepared-image pixel coordinates."""
        s = self.scale
        return np.array([[s, 0.0, -s * self.x0], [0.0, s, -s * self.y0], [0.0, 0.0, 1.0]])

    def intrinsics(self, K: np.ndarray) -> np.ndarray:
        """Intrinsics of the prepared image of a photo with intrinsics ``K``."""
        return self.matrix() @ np.asarray(K, dtype=np.float64)


def crop_box(mask: np.ndarray, size: int, margin: float = DEFAULT_MARGIN) -> Crop:
    """The square crop around a mask's bounding box grown by ``margin`` of its longer side each way."""
    m = np.asarray(mask, dtype=bool)
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if not rows.size:
        raise ValueError("the mask is empty")
    if not margin >= 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    y_lo, y_hi, x_lo, x_hi = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    side = max(1, int(math.ceil(max(x_hi - x_lo, y_hi - y_lo) * (1.0 + 2.0 * float(margin)))))
    x0 = int(math.floor((x_lo + x_hi - side) / 2.0 + 0.5))
    y0 = int(math.floor((y_lo + y_hi - side) / 2.0 + 0.5))
    return Crop(x0, y0, side, int(size))


def _cut(a: np.ndarray, crop: Crop) -> np.ndarray:
    """``a[y0:y0+side, x0:x0+side]`` with zeros where the square leaves the array."""
    H, W = a.shape[:2]
    out = np.zeros((crop.side, crop.side) + a.shape[2:], dtype=a.dtype)
    ya, yb = max(crop.y0, 0), min(crop.y0 + crop.side, H)
    xa, xb = max(crop.x0, 0), min(crop.x0 + crop.side, W)
    if ya < yb and xa < xb:
        out[ya - crop.y0:yb - crop.y0, xa - crop.x0:xb - crop.x0] = a[ya:yb, xa:xb]
    return out


def sample_mask(mask: np.ndarray, crop: Crop) -> np.ndarray:
    """The mask of the prepared image by the pixel-centre rule of docs/DESIGN.md: an output pixel
    is object when the photo pixel under its centre is (empty outside the photo)."""
    H, W = mask.shape
    centres = (np.arange(crop.size) + 0.5) / crop.scale
    ix = np.floor(crop.x0 + centres).astype(np.int64)
    iy = np.floor(crop.y0 + centres).astype(np.int64)
    okx, oky = (ix >= 0) & (ix < W), (iy >= 0) & (iy < H)
    out = mask[np.clip(iy, 0, H - 1)[:, None], np.clip(ix, 0, W - 1)[None, :]]
    return out & oky[:, None] & okx[None, :]


def prepare_photo(rgb: np.ndarray, mask: np.ndarray, size: int, margin: float = DEFAULT_MARGIN,
                  background: str = "black") -> tuple[np.ndarray, np.ndarray, Crop]:
    """A photo as a net input: crop to the mask's box with ``margin``, pad to a square, resize to ``size``.

    Args:
        rgb: (H, W, 3) uint8. mask: (H, W) bool, True on the object.
        size: output width = height in pixels.
        background: ``black`` (pixels outside the mask are black, as the renders'
            background: composited before resizing, and the resized mask's outside set
            to black) or ``keep`` (the photo's own background).

    Returns:
        rgb (size, size, 3) uint8, mask (size, size) bool and the :class:`Crop` (whose
        :meth:`Crop.intrinsics` carries the photo's camera to the prepared image).
    """
    from PIL import Image

    rgb = np.asarray(rgb)
    mask = np.asarray(mask, dtype=bool)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if mask.shape != rgb.shape[:2]:
        raise ValueError(f"mask {mask.shape} does not match the image {rgb.shape[:2]}")
    if background not in BACKGROUNDS:
        raise ValueError(f"background must be one of {BACKGROUNDS}, got {background!r}")
    crop = crop_box(mask, size, margin)
    if background == "black":
        rgb = np.where(mask[..., None], rgb, 0).astype(np.uint8)
    out = np.asarray(Image.fromarray(_cut(rgb, crop)).resize((size, size), Image.BICUBIC))
    m = sample_mask(mask, crop)
    if background == "black":
        out = np.where(m[..., None], out, 0)
    return np.ascontiguousarray(out, dtype=np.uint8), m, crop


def read_photo(image, mask_path, img_size=None) -> tuple[np.ndarray, np.ndarray]:
    """A Pix3D photo and its mask (grey level > 127 = object); InputError naming the file otherwise."""
    from common.limits import open_image

    with open_image(image, "image") as im:
        rgb = np.asarray(im.convert("RGB")).copy()
    with open_image(mask_path, "mask image") as im:
        m = np.asarray(im.convert("L")) > 127
    h, w = rgb.shape[:2]
    if m.shape != (h, w):
        raise InputError(mask_path, f"the mask is {m.shape[1]}x{m.shape[0]} pixels, its photo {image} is {w}x{h}")
    if img_size is not None and tuple(img_size) != (w, h):
        raise InputError(image, f"is {w}x{h} pixels, pix3d.json's img_size says {img_size[0]}x{img_size[1]}")
    if not m.any():
        raise InputError(mask_path, "the mask is empty")
    return rgb, m


# --------------------------------------------------------------------------- rows


def load_model(path, root=None, strict_materials: bool = False):
    """``(normalised Mesh, centre, diagonal)`` of a model file: ``v' = (v - centre) / diagonal``."""
    from .. import mesh as meshlib

    raw = meshlib.validate_mesh(meshlib.load_mesh(path, root=root, strict_materials=strict_materials))
    lo, hi = raw.bounds()
    centre = (lo + hi) * 0.5
    diagonal = float(np.linalg.norm(hi - lo))
    return meshlib.normalise(raw), centre, diagonal


def photo_camera(ref, centre, diagonal, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(K, E) of a Pix3D ref's photo: K in photo pixels, E in the normalised object frame."""
    K = photo_intrinsics(ref.get("focal_length"), width, height)
    E = to_object_frame(photo_extrinsic(ref.get("rot_mat"), ref.get("trans_mat")), centre, diagonal)
    return K, E


def _check_in_front(E: np.ndarray, mesh, where) -> None:
    lo, hi = mesh.bounds()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    z = corners @ E[2, :3] + E[2, 3]
    if z.min() < MIN_DEPTH:
        raise InputError(where, f"the pose puts the model (partly) behind the camera (nearest depth {z.min():.3g})")


def photo_row(ref, config, seed: int, strict_materials: bool = False, margin: float = DEFAULT_MARGIN,
              background: str = "black"):
    """One shard row of a Pix3D ref whose input view is its photograph.

    Returns ``(row, stats, mesh)``: the row of :func:`datagen.render.render_model` with one
    input view, the prepared photo (``rgb``, ``mask``), its camera (``in_extrinsic``, and
    ``in_intrinsic`` (1, 3, 3): the prepared image's K), the aligned ``coord`` and
    ``coord_mask``, plus ``points_1024``, ``photo_mask_iou`` (IoU of ``coord_mask`` with
    the photo's mask), ``photo_box`` (x0, y0, side of the crop in photo pixels) and
    ``photo_size`` (W, H). Raises InputError / MeshError naming the file at fault.
    """
    from dataclasses import replace

    from .. import mesh as meshlib
    from ..groundtruth import coords_from_depth
    from ..mitsuba import MitsubaScene
    from ..render import render_model

    res = int(config.resolution)
    rgb_photo, mask_photo = read_photo(ref.get("image"), ref.get("mask"), ref.get("img_size"))
    H, W = mask_photo.shape
    mesh, centre, diagonal = load_model(ref.path, ref.root, strict_materials)
    K_photo, E = photo_camera(ref, centre, diagonal, W, H)
    _check_in_front(E, mesh, ref.get("image"))
    rgb, mask, crop = prepare_photo(rgb_photo, mask_photo, res, margin, background)
    K = crop.intrinsics(K_photo)
    ss = np.random.SeedSequence(seed)
    s_model, s_dense, s_small = (int(s.generate_state(1)[0]) for s in ss.spawn(3))

    t0 = time.perf_counter()
    Ev = E[None]
    with MitsubaScene(mesh, resolution=res) as scene:
        row, stats = render_model(mesh, replace(config, views=0), s_model, scene=scene)
        xyz, col, nrm = _photo_sample(mesh, row, config.gt, res, float(E[2, 3]), K, s_dense)
        depth, raycast, edge_stats = _photo_depth(scene, xyz, col, nrm, K, Ev, mask, config)
    coord, coord_mask = coords_from_depth(depth, K, Ev)
    stats["photo"] = _photo_figures(depth, coord, coord_mask, raycast, mask, edge_stats, t0)
    photo_iou = stats["photo"]["photo_mask_iou"]
    # the build's per-model figures of the input view are the photo view's
    stats["coord_depth_vs_raycast"] = stats["photo"]["coord_depth_vs_raycast"]
    stats["silhouette_iou"] = stats["photo"]["silhouette_iou"]
    stats["coord_vs_raycast"] = stats["photo"]["coord_vs_raycast"]
    small_pos, small_col, _ = meshlib.sample_surface(mesh, SMALL_GT_POINTS, s_small)
    row.update({
        "rgb": rgb[None], "mask": mask[None], "in_extrinsic": Ev.astype(np.float32),
        "in_intrinsic": K[None].astype(np.float32),
        "coord": coord.astype(np.float16), "coord_mask": coord_mask,
        "points_1024": np.concatenate([small_pos, small_col], axis=1).astype(np.float32),
        "photo_mask_iou": np.float32(photo_iou),
        "photo_box": np.array([crop.x0, crop.y0, crop.side], np.int32),
        "photo_size": np.array([W, H], np.int32),
    })
    return row, stats, mesh


def _photo_sample(mesh, row: dict, gt, res: int, depth_c: float, K: np.ndarray, seed: int):
    """(xyz, colours, normals or None) projected into the photo's view: the row's points for the
    paper's method, else a dense sample sized for this camera's pixel footprint at the object
    (at depth ``depth_c``)."""
    from .. import mesh as meshlib
    from ..groundtruth import projection_sample_size, surface_area

    if gt.method == "paper":
        return row["points"][:, :3].astype(np.float64), row["points"][:, 3:], None
    area = surface_area(mesh)
    n = projection_sample_size(area, res, gt)
    n = int(np.clip(n * ((camera.CAMERA_DISTANCE / camera.intrinsics(res)[0, 0]) / (depth_c / K[0, 0])) ** 2,
                    gt.min_points, gt.max_points))
    xyz, col, nrm = meshlib.sample_surface(mesh, n, seed)
    return xyz, col, nrm if gt.plane_correction else None


def _photo_depth(scene, xyz, col, nrm, K: np.ndarray, Ev: np.ndarray, mask: np.ndarray, config):
    """(depth (1, res, res) of the photo's view, the ray cast (stride, z, hit, position) it is
    checked against, the edge rays' figures)."""
    from ..groundtruth import project_maps

    gt, res = config.gt, int(config.resolution)

    def cast(v, y, x):
        z, hit, _, _ = scene.cast_pixels(Ev, v, y, x, K=K)
        return z, hit

    use_cast = gt.method == "dense" and gt.edge_rays
    edge_stats: dict = {}
    depth, _, _ = project_maps(xyz, col, K, Ev, res, res, gt, normals=nrm, texture_views=0,
                               cast=cast if use_cast else None, hint_mask=mask[None] if use_cast else None,
                               hint_views=np.ones(1, bool) if use_cast else None, stats=edge_stats)
    st = 1 if gt.method == "raycast" else int(config.check_stride)
    vv, yy, xx = np.mgrid[0:1, 0:res:st, 0:res:st]
    rc_z, rc_hit, rc_pos, _ = scene.cast_pixels(Ev, vv.ravel(), yy.ravel(), xx.ravel(), K=K)
    shape = vv.shape
    rc_z, rc_hit, rc_pos = rc_z.reshape(shape), rc_hit.reshape(shape), rc_pos.reshape(shape + (3,))
    if gt.method == "raycast":
        depth = np.where(rc_hit, rc_z, 0).astype(np.float32)
    return depth, (st, rc_z, rc_hit, rc_pos), edge_stats


def _photo_figures(depth, coord, coord_mask, raycast: tuple, mask: np.ndarray, edge_stats: dict, t0: float) -> dict:
    """The photo view's agreement with the ray cast, and its coordinates' mask IoU with the photo's."""
    from ..groundtruth import agreement

    st, rc_z, rc_hit, rc_pos = raycast
    sub = (slice(None), slice(None, None, st), slice(None, None, st))
    cm = coord_mask[sub]
    both = cm & rc_hit
    err = np.linalg.norm(coord[sub] - rc_pos, axis=-1)[both]
    inter, union = (cm & rc_hit).sum(), (cm | rc_hit).sum()
    photo_iou = float((coord_mask[0] & mask).sum() / max((coord_mask[0] | mask).sum(), 1))
    return {
        "check_stride": st,
        "coord_depth_vs_raycast": agreement(depth[sub], rc_z, rc_hit),
        "silhouette_iou": float(inter / max(union, 1)),
        "coord_vs_raycast": {"mean_error": float(err.mean()) if err.size else float("nan"),
                             "fraction_over_0.02": float((err > 0.02).mean()) if err.size else float("nan")},
        "photo_mask_iou": photo_iou,
        "edge_rays": edge_stats,
        "seconds": round(time.perf_counter() - t0, 4),
    }


def source_settings(source: dict) -> dict | None:
    """The photo settings of a catalogue entry's ``source`` (None unless it is Pix3D)."""
    if (source or {}).get("type") != "pix3d":
        return None
    margin = source.get("margin", DEFAULT_MARGIN)
    background = source.get("background", "black")
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not 0 <= margin <= 2:
        raise ValueError(f"source.margin must be a number in [0, 2], got {margin!r}")
    if background not in BACKGROUNDS:
        raise ValueError(f"source.background must be one of {BACKGROUNDS}, got {background!r}")
    return {"margin": float(margin), "background": background}
