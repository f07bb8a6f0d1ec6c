"""The report's pictures: point clouds, training curves, example reconstructions, written as PNG."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from common.files import atomic_path

#: views of the 8 fixed views shown in the example pictures
EXAMPLE_VIEWS = (0, 2, 4, 6)
TILE = 96


def save_png(img, path: Path) -> Path:
    from PIL import Image

    if not isinstance(img, Image.Image):
        img = Image.fromarray(np.ascontiguousarray(img))
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG")
    return path



#: the splat of :func:`render_points`: a 2 x 2 square, the point's pixel at its top left
SQUARE_2X2 = ((0, 1), (1, 0), (1, 1))


def render_points(points, extrinsic, res: int = 128, K=None, background=(255, 255, 255)) -> np.ndarray:
    """A picture of a coloured point cloud with a 2 x 2 splat and a z-test:
    :func:`common.pointview.render_points` with the splat :data:`SQUARE_2X2`, unshaded.

    Args:
        points: (N, 6) float xyz (object frame) + rgb in [0, 1], or (N, 3) (drawn grey).
        extrinsic: (4, 4) world-to-camera. res: image size in pixels.
        K: (3, 3) intrinsics, default ``common.camera.intrinsics(res)``.
        background: uint8 colour of empty pixels.

    Returns:
        (res, res, 3) uint8 image.
    """
    from common import pointview

    return pointview.render_points(points, extrinsic, res, K, splat=SQUARE_2X2, background=background)


def cloud_picture(points, extrinsic, res: int = 128) -> np.ndarray:
    """The report's picture of a cloud: a disc splat of radius 1 and depth shading."""
    from common import pointview

    return pointview.render_points(points, extrinsic, res, splat=1, shade=True)



def plot_losses(runs, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(runs)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.4 * rows), squeeze=False)
    for ax, (name, loss) in zip(axes.flat, runs):
        scope = "epoch" if loss["epoch"] else "step"
        recs = loss[scope]
        x = [r["epoch"] if scope == "epoch" else r["step"] for r in recs]
        any_pos = False
        for col, label in (("train_loss", "train"), ("test_loss", "test")):
            pts = [(xi, r[col]) for xi, r in zip(x, recs) if r.get(col) is not None and math.isfinite(r[col])]
            if pts:
                ax.plot(*zip(*pts), marker="o" if len(pts) < 30 else None, ms=3, label=label)
                any_pos |= any(v > 0 for _, v in pts)
        if any_pos:
            ax.set_yscale("log")
        ax.set_title(name)
        ax.set_xlabel(scope)
        ax.set_ylabel("loss")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path



def example_picture(z: dict) -> tuple[object, list[str], dict]:
    """(PIL image, notes, info) of one example (:func:`pipelines.examples.read_example`); an empty
    array is a part the method did not make (no such net, or an empty cloud)."""
    from common.pictures import colorize_coord, colorize_depth, grid, white_background
    from recon.inference.reconstructor import render_views

    notes = []
    rgb, mask, coord, part, mdcn, tex, cloud, gt = (
        z[k] if z[k].size else None
        for k in ("rgb", "mask", "coord_pred", "part_depth", "mdcn_depth", "mtdcn_texture", "cloud", "gt_points"))
    rows = []
    first = []
    if rgb is not None:
        m = mask.astype(bool) if mask is not None else np.ones(rgb.shape[:2], bool)
        first.append(white_background(np.asarray(rgb, np.uint8), m))
    if coord is not None:
        cm = mask.astype(bool) if mask is not None else None
        first.append(colorize_coord(np.asarray(coord, np.float32), cm))
    if first:
        rows.append(("input, coords", first))
    else:
        notes.append("no input image or coordinates in the file")
    views = [v for v in EXAMPLE_VIEWS]
    if part is not None:
        views = [v for v in views if v < len(part)]
        pd = np.asarray(part, np.float32)
        rows.append(("partial depth", [colorize_depth(pd[v]) for v in views]))
    if mdcn is not None:
        md = np.asarray(mdcn, np.float32)
        views = [v for v in views if v < len(md)]
        valid = md[md > 0]
        lo, hi = (float(valid.min()), float(valid.max())) if valid.size else (None, None)
        rows.append(("MDCN depth", [colorize_depth(md[v], lo, hi) for v in views]))
    if tex is not None:
        t = np.asarray(tex, np.uint8)
        views = [v for v in views if v < len(t)]
        rows.append(("MTDCN texture", [white_background(t[v], mdcn[v] > 0) if mdcn is not None else t[v]
                                       for v in views]))
    E = render_views()  # the two viewpoints the clouds are shown from
    pics = []
    info = {}
    for name, points, missing in (("cloud", cloud, "no fused cloud in the file"),
                                  ("gt", gt, "no ground-truth points in the file")):
        if points is None:
            notes.append(missing)
            continue
        points = np.asarray(points, np.float32)
        info[name] = len(points)
        pics += [cloud_picture(points, E[i]) for i in range(len(E))]
    if pics:
        rows.append(("S_d+t | GT", pics))
    if not rows:
        return None, notes, info
    return grid(rows, tile=TILE), notes, info
