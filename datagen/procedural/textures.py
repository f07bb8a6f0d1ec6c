"""Colours typical of a material kind and the generated textures (wood grain, stripes, checks,
fabric weave, keyboards, screen pictures), all drawn from the shape's random generator."""

from __future__ import annotations

import colorsys

import numpy as np


def _hsv(h: float, s: float, v: float) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(h % 1.0, min(max(s, 0), 1), min(max(v, 0), 1)), dtype=np.float32)


def _colour(rng: np.random.Generator, kind: str) -> np.ndarray:
    """A random (3,) float32 colour in [0, 1] typical of a material kind."""
    u = rng.uniform
    if kind == "wood":
        return _hsv(u(0.05, 0.11), u(0.4, 0.75), u(0.3, 0.85))
    if kind == "metal":
        g = u(0.35, 0.85)
        return _hsv(u(0.5, 0.7), u(0.0, 0.12), g)
    if kind in ("dark", "rubber"):
        return _hsv(u(0, 1), u(0, 0.2), u(0.05, 0.2))
    if kind == "glass":
        return _hsv(u(0.5, 0.65), u(0.3, 0.6), u(0.15, 0.4))
    if kind == "light":
        return _hsv(u(0.1, 0.16), u(0.1, 0.5), u(0.9, 1.0))
    if kind == "fabric":
        return _hsv(u(0, 1), u(0.15, 0.7), u(0.3, 0.9))
    if kind == "white":
        return _hsv(u(0, 1), u(0, 0.1), u(0.82, 0.97))
    # paint / plastic / anything else: saturated
    return _hsv(u(0, 1), u(0.45, 0.95), u(0.45, 0.95))


def _value_noise(rng: np.random.Generator, h: int, w: int, cells: int) -> np.ndarray:
    """(h, w) float64 smooth periodic noise in [0, 1] (bilinear value noise)."""
    g = rng.random((cells, cells))
    y = np.arange(h) * cells / h
    x = np.arange(w) * cells / w
    y0 = np.floor(y).astype(int)
    x0 = np.floor(x).astype(int)
    fy = (y - y0)[:, None]
    fx = (x - x0)[None, :]
    fy, fx = fy * fy * (3 - 2 * fy), fx * fx * (3 - 2 * fx)
    y1, x1 = (y0 + 1) % cells, (x0 + 1) % cells
    a = g[y0][:, x0] * (1 - fx) + g[y0][:, x1] * fx
    b = g[y1][:, x0] * (1 - fx) + g[y1][:, x1] * fx
    return a * (1 - fy) + b * fy


def _to_u8(img: np.ndarray) -> np.ndarray:
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def texture_wood(rng: np.random.Generator, base: np.ndarray, size: int = 128) -> np.ndarray:
    """(size, size, 3) uint8 wood grain around colour ``base``: stretched rings plus fine noise."""
    n = _value_noise(rng, size, size, 4)
    fine = _value_noise(rng, size, size, 32)
    x = np.linspace(0, 1, size)[None, :]
    t = x * rng.uniform(4, 10) + 1.5 * n + 0.15 * fine
    ring = 0.5 + 0.5 * np.sin(2 * np.pi * t)
    shade = 0.6 + 0.4 * ring**2 - 0.1 * fine
    dark = base * 0.55
    return _to_u8(dark + (base - dark) * shade[..., None] * 1.15)


def texture_stripes(rng: np.random.Generator, c1, c2, size: int = 128) -> np.ndarray:
    """(size, size, 3) uint8 stripes of two colours, horizontal or vertical."""
    k = rng.integers(3, 12)
    x = np.arange(size) * k // size
    band = (x % 2).astype(bool)
    img = np.where(band[:, None, None], c1, c2) * np.ones((size, size, 1))
    if rng.random() < 0.5:
        img = img.transpose(1, 0, 2)
    return _to_u8(img)


def texture_checks(rng: np.random.Generator, c1, c2, size: int = 128, k: int | None = None) -> np.ndarray:
    """(size, size, 3) uint8 checkerboard of ``k`` x ``k`` squares."""
    k = int(rng.integers(4, 12)) if k is None else k
    x = np.arange(size) * k // size
    m = ((x[:, None] + x[None, :]) % 2).astype(bool)
    return _to_u8(np.where(m[..., None], c1, c2))


def texture_fabric(rng: np.random.Generator, base: np.ndarray, size: int = 128) -> np.ndarray:
    """(size, size, 3) uint8 woven fabric: a fine weave with mottled noise."""
    x = np.arange(size)
    f = int(rng.integers(16, 40))
    weave = 0.5 + 0.5 * np.sin(2 * np.pi * f * x[:, None] / size) * np.sin(2 * np.pi * f * x[None, :] / size)
    mott = _value_noise(rng, size, size, 8)
    shade = 0.75 + 0.15 * weave + 0.2 * (mott - 0.5)
    return _to_u8(base * shade[..., None])


def texture_keys(rng: np.random.Generator, key: np.ndarray, gap: np.ndarray, size: int = 128) -> np.ndarray:
    """(size//2, size, 3) uint8 keyboard: a grid of keys separated by darker gaps."""
    h, w = size // 2, size
    ky, kx = 5, 14
    yy = (np.arange(h) * ky / h) % 1.0
    xx = (np.arange(w) * kx / w) % 1.0
    key_m = (yy[:, None] > 0.15) & (yy[:, None] < 0.85) & (xx[None, :] > 0.12) & (xx[None, :] < 0.88)
    return _to_u8(np.where(key_m[..., None], key, gap))


def texture_screen(rng: np.random.Generator, size: int = 96) -> np.ndarray:
    """(size, size, 3) uint8 screen image: a vertical gradient with soft blobs (a 'picture')."""
    top, bottom = _colour(rng, "paint"), _colour(rng, "paint") * 0.4
    t = np.linspace(0, 1, size)[:, None, None]
    img = top * (1 - t) + bottom * t
    img = img * np.ones((1, size, 1))
    blob = _value_noise(rng, size, size, 3)
    img = img * (0.6 + 0.6 * blob[..., None])
    return _to_u8(img)

