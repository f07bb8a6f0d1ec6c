"""One RGB image to a coloured point cloud (:func:`predict`; the command line:
``python -m recon predict IMAGE --runs RUN... --out CLOUD.ply``, :mod:`recon.commands.predict`).

The image (PNG or JPEG, RGB or RGBA) must have the nets' resolution (read from
the runs), or is prepared as a Pix3D photograph is for the build
(:func:`datagen.sources.pix3d_photos.prepare_photo`) when ``--mask`` is given or with
``--resize``: cropped to the mask's bounding box grown by ``--margin`` of its
longer side on every side, padded to a square and resized, so that its aspect
ratio is kept (a 640 x 480 photo is not squeezed). The object mask comes from, in
this order: ``--mask`` (a PNG, non-zero grey level = object); the alpha
channel of the image (alpha > 127 = object) when it has a non-opaque one; or
the plain-background rule (:func:`background_mask`): pixels close to the
background colour (``--background auto``: the median colour of the image
border, or ``white`` / ``black``) and connected to the border are background.

The nets were trained on renders with a black background, so pixels outside
the mask are set to black before the 2D-3D net sees the image.

Writes ``CLOUD.ply`` (binary little-endian PLY, float x y z + uchar red green
blue, object frame; :func:`common.ply.write_ply`) and ``CLOUD.png``: the
cloud from two viewpoints (:func:`recon.inference.reconstructor.render_cloud`) and the
intermediate maps (input, mask, predicted coordinates, partial views,
completed depth and texture views) in one figure.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.ply import write_ply
from common.files import atomic_path, check_writable
from common.limits import open_image
from datagen.sources.pix3d_photos import DEFAULT_MARGIN, prepare_photo
from common.pictures import colorize_coord, colorize_depth, grid, white_background

from common.options import option

from recon.device import device_option
from recon.inference.reconstructor import InputError, Reconstructor, render_cloud, render_views

log = logging.getLogger(__name__)

#: Preference of ``--method auto``: the first cloud the runs allow.
AUTO_ORDER = ("S_d+t", "S_dt", "S_d", "P_d")
#: Depth range of the figure's colour map (objects within radius 0.5 at distance 2).
DEPTH_RANGE = (1.5, 2.5)


def load_image(path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read an image file: ``(rgb (H, W, 3) uint8, alpha (H, W) uint8 or None)``.

    ``alpha`` is None when the image has no alpha channel. Raises
    :class:`common.errors.InputError` naming the file when it is missing, not an image, or over
    the pixel cap (:func:`common.limits.open_image`, checked before it is decoded).
    """
    with open_image(path, "image") as im:
        has_alpha = im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info)
        if has_alpha:
            a = np.asarray(im.convert("RGBA"))
            return np.ascontiguousarray(a[..., :3]), np.ascontiguousarray(a[..., 3])
        return np.asarray(im.convert("RGB")).copy(), None


def load_mask(path, shape: tuple[int, int]) -> np.ndarray:
    """A mask image as an (H, W) bool array (non-zero grey level = object); must be ``shape``."""
    with open_image(path, "mask image") as im:
        m = np.asarray(im.convert("L")) > 0
    if m.shape != tuple(shape):
        raise InputError(path, f"the mask is {m.shape[1]}x{m.shape[0]} pixels, the image is {shape[1]}x{shape[0]}")
    return m


def background_mask(rgb, background: str = "auto", tolerance: int = 16) -> np.ndarray:
    """Object mask of an image on a plain background.

    A pixel is background when every channel is within ``tolerance`` of the
    background colour and it is connected (4-neighbours) to the image border
    through such pixels; everything else is the object.

    Args:
        rgb: (H, W, 3) uint8.
        background: ``auto`` (the per-channel median of the border pixels), ``white`` or ``black``.
        tolerance: largest per-channel difference (0..255) from the background colour.

    Returns:
        (H, W) bool, True on the object.
    """
    from scipy import ndimage

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
    if background == "white":
        colour = np.array([255, 255, 255])
    elif background == "black":
        colour = np.array([0, 0, 0])
    elif background == "auto":
        border = np.concatenate([rgb[0], rgb[-1], rgb[:, 0], rgb[:, -1]]).astype(np.int32)
        colour = np.median(border, axis=0)
    else:
        raise ValueError(f"background must be auto, white or black, got {background!r}")
    close = np.all(np.abs(rgb.astype(np.int32) - colour) <= tolerance, axis=-1)
    labels, _ = ndimage.label(close)
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    edge = edge[edge > 0]
    return ~(np.isin(labels, edge) & close)


def prepare(image, reconstructor: Reconstructor, mask=None, background: str = "auto", resize: bool = False,
            tolerance: int = 16, margin: float = DEFAULT_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """The net input of an image file: ``(rgb (H, W, 3) uint8 with black background, mask (H, W) bool)``.

    See the module docstring for the mask rules. An image of another size than the
    nets' is cropped, padded and resized (:func:`datagen.sources.pix3d_photos.prepare_photo`, the
    Pix3D build's preparation) when ``mask`` is given or ``resize``. Raises
    :class:`InputError` for a wrong size (without ``mask`` or ``resize``) or an empty mask.
    """
    rgb, alpha = load_image(image)
    h, w = rgb.shape[:2]
    if mask is not None:
        m = load_mask(mask, (h, w))
        how = f"mask file {mask}"
    elif alpha is not None and (alpha < 255).any():
        m = alpha > 127
        how = "the alpha channel"
    else:
        m = background_mask(rgb, background, tolerance)
        how = f"the {background} background rule (tolerance {tolerance})"
    res = reconstructor.resolution
    crop = res is not None and (h, w) != tuple(res)
    if crop and not (resize or mask is not None):
        raise InputError(image, f"is {w}x{h} pixels, the nets expect {res[1]}x{res[0]} "
                                "(pass --resize, or --mask, to crop it to the object and resize it)")
    if not m.any():
        raise InputError(image, f"the object mask is empty (from {how}); "
                                "give --mask, an alpha channel or an image on a plain background")
    if crop:
        if res[0] != res[1]:
            raise InputError(image, f"the nets' input is not square ({res[1]}x{res[0]})")
        if not margin >= 0:
            raise InputError("--margin", f"must be >= 0, got {margin}")
        rgb, m, box = prepare_photo(rgb, m, int(res[0]), margin)
        log.info("cropped to %d x %d pixels at (%d, %d), resized to %d x %d", box.side, box.side, box.x0,
                 box.y0, res[1], res[0])
        if not m.any():
            raise InputError(image, f"the object mask is empty after resizing to {res[1]}x{res[0]} (from {how})")
    rgb = np.where(m[..., None], rgb, 0).astype(np.uint8)
    log.info("mask from %s: %d object pixels", how, int(m.sum()))
    return rgb, m


def figure(result: dict, rgb: np.ndarray, cloud: np.ndarray, method: str, tile: int = 128):
    """The PNG figure (a PIL image) of one reconstruction: the cloud from two viewpoints,
    the input, its mask and predicted coordinates, and the partial and completed views."""
    lo, hi = DEPTH_RANGE
    mask = result["mask"]

    def depth_row(d):
        return [colorize_depth(v, lo, hi) for v in d]

    def tex_row(t, d):
        return [white_background(t[i], d[i] > 0) for i in range(len(t))]

    views = render_views()
    silhouette = np.repeat(np.where(mask, 0, 255).astype(np.uint8)[..., None], 3, axis=-1)  # black object
    rows = [
        (f"cloud {method}", [render_cloud(cloud, E, res=tile, splat=1) for E in views]),
        ("input / mask / coords", [white_background(rgb, mask), silhouette, colorize_coord(result["coord"], mask)]),
        ("partial depth", depth_row(result["part_depth"])),
        ("partial texture", tex_row(result["part_texture"], result["part_depth"])),
    ]
    if "mdcn_depth" in result:
        rows.append(("MDCN depth", depth_row(result["mdcn_depth"])))
    if "mtdcn_depth" in result:
        rows.append(("MTDCN depth", depth_row(result["mtdcn_depth"])))
        rows.append(("MTDCN texture", tex_row(result["mtdcn_texture"], result["mtdcn_depth"])))
    return grid(rows, tile=tile)


@dataclass(kw_only=True)
class PredictOptions:
    """The settings of :func:`predict`, each also an option of ``python -m recon predict``; the
    command's image and files are :class:`recon.commands.predict.PredictCommand`."""

    mask: str | None = option(None, help="object mask image (non-zero = object)")
    background: str = option("auto", choices=("auto", "white", "black"),
                             help="plain-background colour for the mask when there is no --mask or alpha")
    tolerance: int = option(16, range=(0, 255), unit="grey levels", help="background colour tolerance")
    resize: bool = option(False, help="crop the image to the object (its mask's box with --margin), pad it to a "
                                      "square and resize it to the nets' resolution (done anyway when --mask "
                                      "is given)")
    margin: float = option(DEFAULT_MARGIN, range=(0, None), unit="fraction of the box's longer side",
                           help="margin around the mask's box")
    method: str = option("auto", choices=("auto",) + AUTO_ORDER, help="which cloud to write")
    device: str = device_option("cpu")


def predict(image, runs, out, options: PredictOptions | None = None,
            reconstructor: Reconstructor | None = None) -> dict:
    """Reconstruct one image file and write ``out`` (PLY) and ``out`` with suffix ``.png``.

    Args:
        image: PNG/JPEG path. runs: run folders (coord required; mdcn, mtdcn optional).
        out: PLY path (its folder is created).
        options: :class:`PredictOptions` (default ``PredictOptions()``): ``mask``,
            ``background``, ``resize``, ``tolerance``, ``margin``: see :func:`prepare`;
            ``method``: ``auto`` (first of :data:`AUTO_ORDER` the runs allow) or one of
            ``S_d+t``, ``S_dt``, ``S_d``, ``P_d``; ``device``: torch device.
        reconstructor: reuse a loaded one instead of ``runs``.

    Returns:
        dict with ``ply`` and ``png`` (paths), ``method``, ``n_points``, ``cloud``
        ((N, 6) float32) and ``result`` (the :meth:`Reconstructor.reconstruct` dict).
    """
    o = PredictOptions() if options is None else options
    out = Path(out)
    for path in (out, out.with_suffix(".png")):
        check_writable(path, kind="file")
    if not 0 <= o.tolerance <= 255:
        raise InputError("--tolerance", f"must be in 0..255, got {o.tolerance}")
    rec = reconstructor if reconstructor is not None else Reconstructor.from_runs(list(runs), device=o.device)
    if "coord" not in rec.nets:
        raise InputError("--runs", "the runs must include a coord (2D-3D) run")
    method = o.method
    if method == "auto":
        method = next(m for m in AUTO_ORDER if m in rec.methods)
    elif method not in rec.methods:
        raise InputError("--method", f"{method!r} needs runs that were not given "
                                     f"(available: {', '.join(rec.methods)})")
    rgb, m = prepare(image, rec, o.mask, o.background, o.resize, o.tolerance, o.margin)
    result = rec.reconstruct(rgb, m)
    cloud = result[method]
    if cloud.shape[0] == 0:
        log.warning("the %s cloud is empty", method)
    out.parent.mkdir(parents=True, exist_ok=True)
    png = out.with_suffix(".png")
    with atomic_path(out) as tmp:
        write_ply(tmp, cloud)
    with atomic_path(png) as tmp:
        figure(result, rgb, cloud, method).save(tmp, format="PNG")
    return {"ply": out, "png": png, "method": method, "n_points": int(cloud.shape[0]), "cloud": cloud,
            "result": result}
