"""Pictures a person can read at a glance: depth and object-coordinate images in colour, white
backgrounds, labelled grids of tiles."""

from __future__ import annotations

import numpy as np

#: anchors of a perceptual blue-to-yellow colour map (viridis-like)
_CMAP = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64
)


def colorize_depth(depth: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """(H, W) depth (0 = empty) to (H, W, 3) uint8: near is yellow, far is purple, empty is white."""
    valid = depth > 0
    out = np.full(depth.shape + (3,), 255, np.uint8)
    if not valid.any():
        return out
    lo = float(depth[valid].min()) if lo is None else lo
    hi = float(depth[valid].max()) if hi is None else hi
    t = 1.0 - np.clip((depth[valid] - lo) / max(hi - lo, 1e-6), 0, 1)
    x = t * (len(_CMAP) - 1)
    i = np.minimum(x.astype(int), len(_CMAP) - 2)
    f = (x - i)[:, None]
    out[valid] = np.round(_CMAP[i] * (1 - f) + _CMAP[i + 1] * f).astype(np.uint8)
    return out


def colorize_coord(coord: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) object coordinates (about [-0.5, 0.5]) to RGB (x -> red, y -> green, z -> blue)."""
    c = np.asarray(coord, dtype=np.float32)
    if mask is None:
        mask = np.any(c != 0, axis=-1)
    out = np.full(c.shape, 255, np.uint8)
    out[mask] = np.clip(np.round((c[mask] + 0.5) * 255), 0, 255).astype(np.uint8)
    return out


def white_background(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.array(img, copy=True)
    out[~mask] = 255
    return out


def grid(rows: list[tuple[str, list[np.ndarray]]], tile: int = 128, pad: int = 2, label_width: int = 110):
    """A labelled grid of uint8 tiles as a PIL image: one row per (label, tiles)."""
    from PIL import Image, ImageDraw

    ncol = max(len(t) for _, t in rows)
    W = label_width + ncol * (tile + pad) + pad
    H = len(rows) * (tile + pad) + pad
    canvas = Image.new("RGB", (W, H), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for r, (label, tiles) in enumerate(rows):
        y = pad + r * (tile + pad)
        draw.text((4, y + tile // 2 - 6), label, fill=(0, 0, 0))
        for c, t in enumerate(tiles):
            im = Image.fromarray(np.ascontiguousarray(t))
            if im.size != (tile, tile):
                im = im.resize((tile, tile), Image.NEAREST)
            canvas.paste(im, (label_width + pad + c * (tile + pad), y))
    return canvas
