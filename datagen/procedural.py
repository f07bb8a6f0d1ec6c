"""The built-in procedural shape library: coloured, partly textured parametric families.

Each of the 19 categories of the paper (13 seen ShapeNet training categories and
6 unseen ones) is a parametric family built from the closed primitives of
:mod:`datagen.primitives`. A shape is a deterministic function of
``(category, index, seed)``. The object frame is ShapeNet's: y up, the front of
the object facing -z; units are roughly metres of a unit-sized object (the
pipeline normalises). Every part of a shape is one material (a
:class:`~datagen.meshdata.MeshPart`): a plain ``color``, per-vertex colours
(gradients, one colour per piece) or a generated texture (wood grain, stripes,
checks, fabric weave, screen images) with UVs in OBJ convention.

``python -m datagen.procedural --sheet OUT.png`` writes a contact sheet.
"""

from __future__ import annotations

import colorsys
import logging
import zlib
from typing import Callable

import numpy as np

from . import primitives as P
from .meshdata import Mesh, MeshPart

log = logging.getLogger(__name__)

#: The 13 ShapeNet categories the paper trains on.
SEEN_CATEGORIES: tuple[str, ...] = (
    "airplane", "bench", "cabinet", "car", "chair", "display", "lamp",
    "loudspeaker", "rifle", "sofa", "table", "telephone", "vessel",
)  # fmt: skip
#: The paper's 6 unseen ShapeNet categories (never trained on).
UNSEEN_CATEGORIES: tuple[str, ...] = ("bed", "bookshelf", "guitar", "laptop", "motorcycle", "train")
#: All categories, seen first.
CATEGORIES: tuple[str, ...] = SEEN_CATEGORIES + UNSEEN_CATEGORIES

# --------------------------------------------------------------------------- colours and textures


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


# --------------------------------------------------------------------------- builder


class _Builder:
    """Collects primitives per named part, each part with a material kind."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.parts: dict[str, tuple[str, list[P.Prim]]] = {}

    def add(self, name: str, kind: str, *prims: P.Prim) -> None:
        if name not in self.parts:
            self.parts[name] = (kind, [])
        self.parts[name][1].extend(prims)

    def transform_part(self, name: str, R=None, t=(0.0, 0.0, 0.0), pivot=(0.0, 0.0, 0.0)) -> None:
        kind, prims = self.parts[name]
        self.parts[name] = (kind, [P.transform(p, R, t, pivot) for p in prims])


_TEXTURED_KINDS = {"wood", "fabric", "screen", "keys"}


def _materialise(b: _Builder) -> list[MeshPart]:
    """Turn the builder's parts into MeshParts with random per-instance appearance.

    Styles per kind: wood -> wood-grain texture or plain; fabric -> weave,
    stripes, checks or plain; paint/plastic/metal -> plain or a vertex-colour
    gradient; ``multi`` -> one random vertex colour per primitive (e.g. books);
    screen/keys -> generated images. If nothing came out textured or
    vertex-coloured, the largest part gets a gradient.
    """
    rng = b.rng
    out: list[MeshPart] = []
    fancy = False
    for name, (kind, prims) in b.parts.items():
        pr = P.merge(prims)
        v = pr.vertices
        part = MeshPart(vertices=v, faces=pr.faces, uv=pr.uv, name=name)
        base = _colour(rng, kind)
        part.color = base
        r = rng.random()
        if kind == "wood" and r < 0.75:
            part.texture = texture_wood(rng, base, int(rng.choice([64, 128, 256])))
            part.color = np.ones(3, np.float32)
        elif kind == "fabric" and r < 0.75:
            if r < 0.4:
                part.texture = texture_fabric(rng, base)
            elif r < 0.6:
                part.texture = texture_stripes(rng, base, _colour(rng, "fabric"))
            else:
                part.texture = texture_checks(rng, base, _colour(rng, "fabric"))
            part.color = np.ones(3, np.float32)
        elif kind == "screen":
            part.texture = texture_screen(rng)
            part.color = np.ones(3, np.float32)
        elif kind == "keys":
            part.texture = texture_keys(rng, _colour(rng, "white") * rng.uniform(0.2, 1.0), _colour(rng, "dark"))
            part.color = np.ones(3, np.float32)
        elif kind == "multi":
            cols = [np.broadcast_to(_colour(rng, "paint"), (len(p.vertices), 3)) for p in prims]
            part.vertex_colors = np.concatenate(cols).astype(np.float32)
        elif kind in ("paint", "metal", "plastic") and r < 0.4:
            part.vertex_colors = _gradient(rng, v, base, kind)
        fancy |= part.texture is not None or part.vertex_colors is not None
        out.append(part)
    if not fancy:
        big = max(out, key=lambda p: len(p.faces))
        big.vertex_colors = _gradient(rng, big.vertices, big.color, "paint")
    return out


def _gradient(rng: np.random.Generator, v: np.ndarray, base: np.ndarray, kind: str) -> np.ndarray:
    """(n, 3) float32 two-colour gradient along a random principal axis of the part."""
    other = _colour(rng, kind)
    ext = np.ptp(v, axis=0)
    ax = int(rng.choice(3, p=(ext + 1e-9) / (ext + 1e-9).sum()))
    t = (v[:, ax] - v[:, ax].min()) / max(ext[ax], 1e-12)
    if rng.random() < 0.5:
        t = 1 - t
    t = t * t * (3 - 2 * t)
    return (base[None] * (1 - t[:, None]) + other[None] * t[:, None]).astype(np.float32)


# --------------------------------------------------------------------------- families
# Each builder fills a _Builder with parts; y up, front towards -z.

box, tube, cone, ell, torus, sweep, rot = P.box, P.tube, P.cone, P.ellipsoid, P.torus, P.sweep, P.rot


def _chair(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    sw, sd, sh, st = u(0.42, 0.6), u(0.4, 0.55), u(0.4, 0.5), u(0.03, 0.08)
    base = r.choice(["legs4", "legs4", "legs3", "star5", "pedestal"])
    round_seat = base in ("legs3", "pedestal") and r.random() < 0.6
    seat_kind = r.choice(["fabric", "wood", "paint"])
    leg_kind = r.choice(["metal", "wood", "dark"])
    if round_seat:
        b.add("seat", seat_kind, tube((0, sh - st, 0), (0, sh, 0), sw / 2, n=32, rings=1))
    else:
        b.add("seat", seat_kind, sweep(P.superellipse(32, sw / 2, sd / 2, u(3, 8)), [sh - st, sh], axis="y"))
    ytop = sh - st
    if base == "legs4":
        lt, splay = u(0.02, 0.045), u(0, 0.06)
        sq = r.random() < 0.5
        for sx in (-1, 1):
            for sz in (-1, 1):
                top = np.array([sx * (sw / 2 - lt * 1.5), ytop, sz * (sd / 2 - lt * 1.5)])
                bot = top + (sx * splay, -ytop, sz * splay)
                bot[1] = 0.0
                if sq and splay == 0:
                    b.add("legs", leg_kind, box((lt, ytop, lt), (top + bot) / 2))
                else:
                    b.add("legs", leg_kind, tube(bot, top, lt / 2 * 1.2, lt / 2, n=12))
        if r.random() < 0.5:  # stretchers
            y = ytop * u(0.2, 0.4)
            for sx in (-1, 1):
                b.add("legs", leg_kind, tube((sx * (sw / 2 - lt * 1.5), y, -sd / 2 + lt), (sx * (sw / 2 - lt * 1.5), y, sd / 2 - lt), lt / 3, n=8, rings=1))
    elif base == "legs3":
        lt = u(0.02, 0.04)
        rr = (sw / 2 if round_seat else min(sw, sd) / 2) * 0.8
        for k in range(3):
            a = np.pi / 2 + 2 * np.pi * k / 3
            d = np.array([np.cos(a), 0, np.sin(a)])
            b.add("legs", leg_kind, tube(d * rr * 1.25, d * rr * 0.8 + (0, ytop, 0), lt / 2 * 1.2, lt / 2, n=12))
    elif base == "star5":
        ch = u(0.06, 0.09)
        b.add("legs", leg_kind, tube((0, ch, 0), (0, ytop, 0), u(0.02, 0.035), n=16))
        L = u(0.25, 0.33)
        for k in range(5):
            a = 2 * np.pi * k / 5 + np.pi / 2
            d = np.array([np.cos(a), 0, np.sin(a)])
            b.add("legs", leg_kind, tube((0, ch, 0), d * L + (0, ch - 0.01, 0), 0.022, 0.015, n=10, rings=1))
            b.add("wheels", "dark", ell(d * L + (0, 0.025, 0), (0.02, 0.025, 0.025), n=10, m=6))
    else:  # pedestal
        b.add("legs", leg_kind, tube((0, 0.02, 0), (0, ytop, 0), u(0.03, 0.06), n=20))
        b.add("legs", leg_kind, tube((0, 0, 0), (0, 0.03, 0), u(0.18, 0.26), u(0.12, 0.18), n=32, rings=1))
    # back
    bh, bt = u(0.3, 0.6), u(0.025, 0.05)
    backs = ["solid", "vslats", "hslats", "frame", "round"]
    style = r.choice(backs)
    zb = (sd / 2 - bt / 2) if not round_seat else sw / 2 * 0.85
    bw = sw if not round_seat else sw * 0.8
    bk = seat_kind if r.random() < 0.6 else r.choice(["wood", "paint", "fabric"])
    if style == "solid":
        b.add("back", bk, box((bw, bh, bt), (0, sh + bh / 2, zb)))
    elif style == "round":
        b.add("back", bk, sweep(P.superellipse(32, bw / 2, bh / 2, u(2, 4)), [zb - bt / 2, zb + bt / 2], axis="z", dy=sh + bh * 0.55))
    elif style != "none":
        pw = u(0.025, 0.045)
        for sx in (-1, 1):
            b.add("back", bk, box((pw, bh, bt), (sx * (bw / 2 - pw / 2), sh + bh / 2, zb)))
        rail = u(0.03, 0.08)
        b.add("back", bk, box((bw, rail, bt), (0, sh + bh - rail / 2, zb)))
        inner = bw - 2 * pw
        if style == "vslats":
            k = int(r.integers(1, 6))
            w = inner / (2 * k + 1)
            for i in range(k):
                x = -inner / 2 + w * (2 * i + 1.5)
                b.add("back", bk, box((w, bh - rail, bt * 0.7), (x, sh + (bh - rail) / 2, zb)))
        elif style == "hslats":
            k = int(r.integers(1, 4))
            for i in range(k):
                y = sh + (bh - rail) * (i + 0.5) / (k + 0.5)
                b.add("back", bk, box((inner, rail * 0.7, bt * 0.7), (0, y, zb)))
        else:  # frame: a low rail, a hole in the middle
            b.add("back", bk, box((inner, rail * 0.6, bt), (0, sh + rail * 0.3 + 0.03, zb)))
    if style != "none":
        tilt = u(0.0, 0.3)
        b.transform_part("back", rot("x", tilt), pivot=(0, sh, zb))
    if r.random() < 0.4 and not round_seat:  # arms
        ah, ak = u(0.17, 0.25), r.choice([leg_kind, seat_kind])
        for sx in (-1, 1):
            x = sx * (sw / 2 - 0.015)
            b.add("arms", ak, box((0.04, 0.03, sd * 0.85), (x, sh + ah, 0.02)))
            b.add("arms", ak, tube((x, sh, -sd / 2 + 0.06), (x, sh + ah, -sd / 2 + 0.06), 0.015, n=10, rings=2))


def _table(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    shape = r.choice(["rect", "rect", "round", "oval"])
    w = u(0.8, 1.6)
    d = w * u(0.45, 0.9) if shape != "round" else w
    h, tt = u(0.45, 0.8), u(0.025, 0.06)
    legs = r.choice(["4", "1", "3", "trestle"] if shape != "rect" else ["4", "4", "trestle", "1"])
    tk, lk = "wood", r.choice(["wood", "metal", "dark", "paint"])
    if shape == "rect":
        b.add("top", tk, box((w, tt, d), (0, h - tt / 2, 0)))
    else:
        b.add("top", tk, sweep(P.superellipse(48, w / 2, d / 2, 2.0), [h - tt, h], axis="y"))
    yl = h - tt
    inset = 0.06 if shape == "rect" else 0.2
    if legs == "4":
        lt = u(0.03, 0.07)
        px, pz = w / 2 - lt - inset * w * 0.5, d / 2 - lt - inset * d * 0.5
        for sx in (-1, 1):
            for sz in (-1, 1):
                if shape == "rect":
                    b.add("legs", lk, box((lt, yl, lt), (sx * px, yl / 2, sz * pz)))
                else:
                    b.add("legs", lk, tube((sx * px, 0, sz * pz), (sx * px, yl, sz * pz), lt / 2, n=14))
        if shape == "rect" and r.random() < 0.6:  # apron
            ah = u(0.05, 0.12)
            b.add("legs", lk, box((2 * px, ah, lt * 0.6), (0, yl - ah / 2, pz)), box((2 * px, ah, lt * 0.6), (0, yl - ah / 2, -pz)))
            b.add("legs", lk, box((lt * 0.6, ah, 2 * pz), (px, yl - ah / 2, 0)), box((lt * 0.6, ah, 2 * pz), (-px, yl - ah / 2, 0)))
        if r.random() < 0.45:
            sy = yl * u(0.15, 0.35)
            b.add("shelf", r.choice(["wood", "paint"]), box((2 * px + lt, 0.02, 2 * pz + lt), (0, sy, 0)))
    elif legs == "3":
        for k in range(3):
            a = 2 * np.pi * k / 3
            dd = np.array([np.cos(a) * w / 2, 0, np.sin(a) * d / 2]) * 0.6
            b.add("legs", lk, tube(dd * 1.3, dd + (0, yl, 0), 0.02, 0.025, n=12))
    elif legs == "1":
        b.add("legs", lk, tube((0, 0.03, 0), (0, yl, 0), u(0.03, 0.08), n=20))
        if r.random() < 0.5:
            b.add("legs", lk, tube((0, 0, 0), (0, 0.04, 0), min(w, d) * u(0.2, 0.35), n=32, rings=1))
        else:
            for k in range(4):
                a = np.pi / 4 + np.pi / 2 * k
                dd = np.array([np.cos(a), 0, np.sin(a)]) * min(w, d) * 0.35
                b.add("legs", lk, tube((0, 0.03, 0), dd + (0, 0.015, 0), 0.03, 0.015, n=10, rings=1))
    else:  # trestle: two solid end panels and a stretcher
        pt = u(0.03, 0.06)
        for sx in (-1, 1):
            x = sx * (w / 2 - 0.12)
            b.add("legs", lk, box((pt, yl, d * 0.6), (x, yl / 2, 0)))
            b.add("legs", lk, box((pt * 1.5, 0.04, d * 0.8), (x, 0.02, 0)))
        b.add("legs", lk, box((w - 0.24, 0.05, 0.04), (0, yl * 0.3, 0)))


def _shade(rtop, rbot, height, thick, n=32):
    """A hollow lamp shade along y from y=0 (rbot) to y=height (rtop), as one closed shell."""
    prof = P.circle(n)
    outer = np.stack([P.place(prof * rbot, (0, 0, 0), (1, 0, 0), (0, 0, 1)), P.place(prof * rtop, (0, height, 0), (1, 0, 0), (0, 0, 1))])
    inner = np.stack([P.place(prof * (rbot - thick), (0, 0, 0), (1, 0, 0), (0, 0, 1)), P.place(prof * (rtop - thick), (0, height, 0), (1, 0, 0), (0, 0, 1))])
    return P.shell(outer, inner)


def _lamp(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["floor", "table", "desk", "arc"])
    bk, pk, sk = r.choice(["metal", "paint", "dark"]), "metal", r.choice(["fabric", "paint", "white"])
    br = u(0.1, 0.18)
    if r.random() < 0.6:
        b.add("base", bk, tube((0, 0, 0), (0, u(0.02, 0.05), 0), br, br * u(0.7, 1.0), n=32, rings=1))
    else:
        b.add("base", bk, box((br * 2, u(0.02, 0.05), br * 2 * u(0.6, 1.0)), (0, 0.02, 0)))
    pr = u(0.008, 0.016)
    if kind == "floor":
        H = u(1.2, 1.7)
        b.add("pole", pk, tube((0, 0.02, 0), (0, H, 0), pr, n=10, rings=4))
        rb, rt, sh = u(0.15, 0.25), u(0.08, 0.16), u(0.15, 0.3)
        b.add("shade", sk, P.transform(_shade(rt, rb, sh, 0.006), t=(0, H - sh * 0.6, 0)))
        b.add("bulb", "light", ell((0, H - sh * 0.5, 0), (0.04, 0.05, 0.04), n=12, m=8))
    elif kind == "table":
        H = u(0.25, 0.45)
        prof = P.circle(24)
        ys = np.linspace(0.03, H, 8)
        rad = u(0.04, 0.1) * (1 + u(0.2, 0.8) * np.sin(np.linspace(0, np.pi, 8)) ** u(1, 3))
        b.add("body", r.choice(["paint", "white", "wood"]), sweep(prof, ys, axis="y", sx=rad, sy=rad))
        b.add("pole", pk, tube((0, H, 0), (0, H + 0.1, 0), pr, n=8, rings=1))
        rb, rt, sh = u(0.17, 0.28), u(0.1, 0.2), u(0.18, 0.3)
        b.add("shade", sk, P.transform(_shade(rt, rb, sh, 0.006), t=(0, H + 0.02, 0)))
        b.add("bulb", "light", ell((0, H + 0.12, 0), (0.04, 0.05, 0.04), n=12, m=8))
    else:
        # a jointed or curved arm as a polyline of thin tubes, ending in a downward shade
        if kind == "desk":
            a1, a2 = u(-0.4, 0.3), u(0.8, 1.6)
            l1, l2 = u(0.3, 0.45), u(0.25, 0.4)
            p0 = np.array([0, 0.03, br * 0.5])
            p1 = p0 + l1 * np.array([0, np.cos(a1), np.sin(a1)])
            p2 = p1 + l2 * np.array([0, np.cos(a2), -np.sin(a2)])
            pts = [p0, p1, p2]
            b.add("joints", "dark", ell(p1, (0.02, 0.02, 0.02), n=10, m=6))
        else:
            H, reach = u(1.2, 1.7), u(0.5, 0.9)
            t = np.linspace(0, np.pi * 0.85, 9)
            pts = [np.array([0, 0.03 + H * np.sin(tt) if tt < np.pi / 2 else 0.03 + H * (0.7 + 0.3 * np.sin(tt)), -reach * (1 - np.cos(tt)) / 2]) for tt in t]
            pts[0] = np.array([0, 0.03, 0])
        for p, q in zip(pts[:-1], pts[1:]):
            b.add("pole", pk, tube(p, q, pr, n=10, rings=2))
        end = pts[-1]
        rb, rt, sh = u(0.08, 0.16), u(0.03, 0.06), u(0.1, 0.2)
        b.add("shade", sk if kind == "arc" else r.choice(["paint", "metal"]), P.transform(_shade(rt, rb, sh, 0.005, n=28), t=end - (0, sh * 0.9, 0)))
        b.add("bulb", "light", ell(end - (0, sh * 0.8, 0), (0.03, 0.035, 0.03), n=12, m=8))


def _airfoil(n=16, t=0.12):
    return P.superellipse(n, 0.5, 0.5 * t, 2.0)


def _airplane(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["jet", "jet", "prop", "fighter"])
    L = 1.0
    rf = u(0.04, 0.065) if kind != "prop" else u(0.035, 0.05)
    ns = 16
    s = np.linspace(0, 1, ns)
    rad = rf * np.clip(np.sqrt(np.clip(s / u(0.1, 0.2), 0.002, 1)), 0.04, 1)
    tail = s > 0.7
    rad[tail] *= 1 - 0.75 * ((s[tail] - 0.7) / 0.3) ** 1.3
    dy = np.where(tail, rf * 0.5 * ((s - 0.7) / 0.3) ** 2, 0)
    fk = r.choice(["paint", "white", "metal"])
    b.add("fuselage", fk, sweep(P.circle(24), -L / 2 + L * s, axis="z", sx=rad, sy=rad, dy=dy))
    # wings: one loft through tip, root, tip
    span = u(0.7, 1.1) * L
    cr = u(0.15, 0.25) if kind != "fighter" else u(0.35, 0.5)
    ct = cr * (u(0.25, 0.5) if kind != "prop" else u(0.7, 1.0))
    sw = u(0.08, 0.3) if kind != "prop" else u(0.0, 0.05)
    if kind == "fighter":
        span, sw = u(0.45, 0.6), cr * 0.8
    zw = u(-0.1, 0.08)
    yw = rf * (r.choice([-0.5, 0.6]) if kind != "fighter" else 0.0)
    dih = span * u(-0.02, 0.08)
    wk = r.choice([fk, "paint", "metal"])
    b.add("wings", wk, sweep(_airfoil(), [-span / 2, 0, span / 2], axis="x", sx=[ct, cr, ct], sy=[ct, cr, ct], dx=[zw + sw, zw, zw + sw], dy=[yw + dih, yw, yw + dih]))
    # tail
    zt = L / 2 - u(0.06, 0.1)
    ts, cs = span * u(0.25, 0.4), cr * u(0.4, 0.6)
    fh, fc = u(0.1, 0.2), u(0.1, 0.18)
    ttail = r.random() < 0.25 and kind == "jet"
    yfin = dy[-3] + rad[-3] * 0.5
    b.add("tail", wk, sweep(_airfoil(), [yfin, yfin + fh], axis="y", sx=[fc * 0.12, fc * 0.06], sy=[fc, fc * 0.6], dy=[zt, zt + fc * 0.45]))
    yst = yfin + fh * 0.95 if ttail else dy[-3]
    b.add("tail", wk, sweep(_airfoil(), [-ts / 2, 0, ts / 2], axis="x", sx=[cs * 0.5, cs, cs * 0.5], sy=[cs * 0.5, cs, cs * 0.5], dx=[zt + cs * 0.4 + 0.02, zt + 0.02, zt + cs * 0.4 + 0.02], dy=yst))
    if kind == "jet":
        ne = int(r.choice([0, 2, 2, 4]))
        xs = [span * 0.18, span * 0.33][: max(ne // 2, 0)]
        er = u(0.02, 0.035)
        for x in xs:
            for sx in (-1, 1):
                zz = zw + sw * (x / (span / 2)) - 0.05
                b.add("engines", r.choice(["metal", "dark"]) if "engines" not in b.parts else b.parts["engines"][0], tube((sx * x, yw - er * 1.3, zz - 0.08), (sx * x, yw - er * 1.3, zz + 0.06), er, er * 0.8, n=16))
    elif kind == "prop":
        b.add("engines", "dark", cone((0, 0, -L / 2 + 0.01), (0, 0, -L / 2 - 0.04), rf * 0.5, n=12))
        for k in range(int(r.integers(2, 5))):
            a = np.pi * k / 2 if k < 2 else 2 * np.pi * k / 3
            R = rot("z", a + u(0, 0.5))
            b.add("engines", "dark", box((0.015, 0.25, 0.008), (0, 0, -L / 2 - 0.03), R=R, n=1))
    b.add("windows", "glass", ell((0, rad[2] * 0.6, -L / 2 + L * s[2]), (rf * 0.5, rf * 0.35, L * 0.06), n=12, m=8))


def _rifle(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    mk, sk = r.choice(["metal", "dark"]), r.choice(["wood", "wood", "dark", "paint"])
    br = u(0.01, 0.018)
    zr0, zr1 = u(-0.15, -0.05), u(0.12, 0.2)
    rh, rw = u(0.05, 0.09), u(0.035, 0.05)
    b.add("barrel", mk, tube((0, 0, -0.55), (0, 0, zr0 + 0.02), br, n=12, rings=4))
    b.add("receiver", mk, box((rw, rh, zr1 - zr0), (0, -rh * 0.2, (zr0 + zr1) / 2)))
    drop = u(0.02, 0.1)
    sl = u(0.25, 0.35)
    prof = np.array([[zr1, rh * 0.3], [zr1 + sl, rh * 0.3 - drop * 0.5], [zr1 + sl, -rh * 0.3 - drop - u(0.06, 0.1)], [zr1 + sl * 0.3, -rh * 0.8 - drop * 0.4], [zr1, -rh * 0.7]])
    b.add("stock", sk, P.extrude(prof, -rw * 0.45, rw * 0.45, axis="x"))
    if r.random() < 0.7:
        hl = u(0.15, 0.3)
        b.add("stock", sk, box((rw * 0.9, rh * 0.7, hl), (0, -rh * 0.15, zr0 - hl / 2)))
    gz = zr1 - 0.03
    b.add("stock", sk, box((rw * 0.8, 0.1, 0.035), (0, -rh * 0.7 - 0.04, gz), R=rot("x", -0.3)))
    if r.random() < 0.8:
        ml = u(0.06, 0.15)
        b.add("magazine", mk, box((rw * 0.7, ml, 0.05), (0, -rh * 0.7 - ml / 2, zr0 + 0.06), R=rot("x", u(-0.35, 0.05))))
    if r.random() < 0.5:
        sr = u(0.015, 0.025)
        ys = rh * 0.3 + sr + 0.015
        b.add("scope", "dark", tube((0, ys, zr0 - 0.02), (0, ys, zr1 - 0.02), sr, n=16), tube((0, ys, zr0 - 0.06), (0, ys, zr0 - 0.02), sr * 1.4, sr, n=16, rings=1))
        for z in (zr0 + 0.03, zr1 - 0.06):
            b.add("scope", "dark", box((0.012, ys - rh * 0.3, 0.015), (0, (ys + rh * 0.3) / 2, z), n=1))
    if r.random() < 0.3:
        for sx in (-1, 1):
            b.add("barrel", mk, tube((0, -br, -0.35), (sx * 0.06, -0.18, -0.4), 0.005, n=8, rings=1))


def _hull_profile(n=24, deck_pts=6, p=2.0):
    t = np.linspace(np.pi, 2 * np.pi, n - deck_pts)
    c, s = np.cos(t), np.sin(t)
    bottom = np.stack([np.sign(c) * np.abs(c) ** (2 / p), -np.abs(s) ** (2 / p)], 1)
    deck = np.stack([np.linspace(1, -1, deck_pts + 2)[1:-1], np.zeros(deck_pts)], 1)
    return np.concatenate([bottom, deck])


def _vessel(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["sail", "motor", "ship", "rowboat"])
    L = 1.0
    W, D = u(0.12, 0.25), u(0.06, 0.12)
    if kind == "rowboat":
        W, D = u(0.2, 0.3), u(0.08, 0.12)
    s = np.linspace(0, 1, 14)
    bow = np.clip(1 - (1 - np.clip(s / u(0.3, 0.45), 0, 1)) ** 2, 0.04, 1)
    stern = 1 - 0.3 * np.clip((s - 0.8) / 0.2, 0, 1) ** 2
    wid = W / 2 * bow * stern
    dep = D * (0.5 + 0.5 * bow)
    sheer = D * 0.4 * (1 - s) ** 3
    hk = r.choice(["paint", "white", "wood"])
    b.add("hull", hk, sweep(_hull_profile(p=u(1.5, 3.0)), -L / 2 + L * s, axis="z", sx=wid, sy=dep, dy=sheer))
    if kind == "rowboat":  # hollow: seats across, the hull stays solid but low
        for z in (-0.1, 0.15):
            b.add("deck", "wood", box((W * 0.85, 0.015, 0.06), (0, 0.01, z)))
        return
    dk = r.choice(["wood", "white", "paint"])
    if kind == "sail":
        mh = u(0.6, 1.0)
        zm = u(-0.15, 0.0)
        b.add("mast", "metal", tube((0, 0, zm), (0, mh, zm), 0.008, 0.005, n=10, rings=4))
        b.add("mast", "metal", tube((0, 0.08, zm), (0, 0.08, zm + u(0.3, 0.45)), 0.006, n=8, rings=2))
        sail = np.array([[zm + 0.01, 0.09], [zm + 0.01, mh * 0.95], [zm + u(0.3, 0.45), 0.09]])
        sail = np.concatenate([sail, [[(sail[0, 0] + sail[2, 0]) / 2, 0.09]]])
        b.add("sails", r.choice(["white", "fabric"]), P.extrude(sail, -0.003, 0.003, axis="x"))
        if r.random() < 0.6:
            jib = np.array([[zm - 0.01, 0.06], [zm - 0.01, mh * 0.8], [-0.45, 0.05], [(zm - 0.45) / 2, 0.06]])
            b.add("sails", "white", P.extrude(jib, -0.003, 0.003, axis="x"))
        b.add("deck", dk, box((W * 0.3, 0.04, 0.18), (0, 0.02, 0.12)))
    elif kind == "motor":
        cl = u(0.2, 0.35)
        b.add("cabin", dk, box((W * 0.6, u(0.05, 0.09), cl), (0, 0.035, 0.05)))
        b.add("glass", "glass", box((W * 0.55, 0.05, 0.01), (0, 0.09, 0.05 - cl / 2 + 0.02), R=rot("x", -0.5)))
    else:
        levels = int(r.integers(1, 4))
        zc = u(-0.05, 0.2)
        for k in range(levels):
            f = 1 - 0.25 * k
            b.add("cabin", dk, box((W * 0.7 * f, 0.05, 0.3 * f), (0, 0.025 + 0.05 * k, zc)))
        for k in range(int(r.integers(1, 3))):
            b.add("funnel", "paint", tube((0, 0.05 * levels, zc + 0.1 + 0.07 * k), (0, 0.05 * levels + u(0.06, 0.12), zc + 0.11 + 0.07 * k), 0.025, n=14))
        b.add("mast", "metal", tube((0, 0.05 * levels, zc - 0.1), (0, 0.05 * levels + 0.15, zc - 0.1), 0.005, n=8))


def _car(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["sedan", "suv", "sports", "pickup", "van"])
    L = 1.0
    W = u(0.38, 0.46)
    Hb = {"sedan": u(0.12, 0.16), "suv": u(0.16, 0.22), "sports": u(0.09, 0.12), "pickup": u(0.15, 0.2), "van": u(0.15, 0.2)}[kind]
    rw = u(0.075, 0.1)
    clr = rw * u(0.5, 0.9)
    s = np.linspace(0, 1, 12)
    end = np.clip(np.minimum(s / 0.12, (1 - s) / 0.08), 0, 1) ** 0.5
    sy = Hb / 2 * (0.4 + 0.6 * end) * (1 - 0.25 * (1 - s) ** 3)
    sx = W / 2 * (0.8 + 0.2 * end)
    y0 = clr + Hb / 2
    b.add("body", "paint", sweep(P.superellipse(28, 1, 1, u(3, 6)), -L / 2 + L * s, axis="z", sx=sx, sy=sy, dy=y0 + (sy - Hb / 2)))
    ytop = clr + Hb
    c0, c1, ch = {"sedan": (u(-0.2, -0.1), u(0.2, 0.3), u(0.09, 0.13)), "suv": (u(-0.2, -0.1), u(0.4, 0.45), u(0.12, 0.17)),
                  "sports": (u(-0.1, 0.0), u(0.15, 0.25), u(0.07, 0.09)), "pickup": (u(-0.22, -0.12), u(0.05, 0.12), u(0.12, 0.15)),
                  "van": (u(-0.35, -0.3), u(0.44, 0.47), u(0.16, 0.22))}[kind]  # fmt: skip
    cab = np.array([[-0.5, 0.0], [0.5, 0.0], [0.38, 1.0], [-0.38, 1.0]])
    ws = (c1 - c0) * u(0.2, 0.35)
    zs = [c0, c0 + ws, c1 - ws * 0.6, c1]
    b.add("cabin", "glass", sweep(cab, zs, axis="z", sx=W * 0.9, sy=[ch * 0.1, ch, ch, ch * (0.3 if kind not in ("suv", "van") else 0.85)], dy=ytop - 0.01))
    if kind == "pickup":
        bl = L / 2 - c1 - 0.03
        for sx_ in (-1, 1):
            b.add("body", "paint", box((0.02, 0.06, bl), (sx_ * (W / 2 - 0.02), ytop + 0.03, c1 + 0.015 + bl / 2)))
        b.add("body", "paint", box((W - 0.02, 0.06, 0.02), (0, ytop + 0.03, L / 2 - 0.03)))
    wb = L * u(0.55, 0.68)
    tw = u(0.035, 0.06)
    tk = "rubber"
    for sz in (-1, 1):
        for sx_ in (-1, 1):
            c = (sx_ * (W / 2 - tw * 0.4), rw, sz * wb / 2 - 0.02)
            b.add("tires", tk, torus(c, rw - tw / 2, tw / 2, axis="x", n=24, m=10))
            b.add("hubs", "metal", tube((c[0] - tw * 0.35, rw, c[2]), (c[0] + tw * 0.35, rw, c[2]), rw - tw * 0.8, n=20, rings=1))
    if r.random() < 0.7:
        for sx_ in (-1, 1):
            b.add("lights", "light", ell((sx_ * W * 0.32, y0 + Hb * 0.1, -L / 2 + 0.02), (0.04, 0.015, 0.02), n=10, m=6))


def _display(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["neck", "neck", "vlegs", "crt", "panel"])
    w = u(0.5, 0.9)
    h = w * u(0.5, 0.75)
    d = u(0.02, 0.05)
    sh = u(0.1, 0.2) if kind != "panel" else 0.0
    yc = sh + h / 2
    fk = r.choice(["dark", "metal", "paint", "white"])
    b.add("frame", fk, box((w, h, d), (0, yc, 0)))
    bz = u(0.01, 0.04)
    b.add("screen", "screen", box((w - 2 * bz, h - 2 * bz, 0.004), (0, yc, -d / 2 - 0.001)))
    if kind == "neck":
        nw = u(0.04, 0.12)
        b.add("stand", fk, box((nw, sh + h * 0.4, 0.025), (0, (sh + h * 0.4) / 2, d / 2 + 0.015)))
        if r.random() < 0.5:
            b.add("stand", fk, box((u(0.2, 0.35), 0.02, u(0.15, 0.22)), (0, 0.01, 0.02)))
        else:
            b.add("stand", fk, sweep(P.superellipse(32, u(0.1, 0.18), u(0.07, 0.11), 2.0), [0, 0.02], axis="y", dy=0.02))
    elif kind == "vlegs":
        for sx in (-1, 1):
            b.add("stand", fk, box((0.02, sh + 0.05, 0.02), (sx * w * 0.35, (sh + 0.05) / 2, 0), R=rot("z", sx * 0.3)))
            b.add("stand", fk, box((0.03, 0.015, 0.15), (sx * (w * 0.35 + 0.03), 0.0075, 0)))
    elif kind == "crt":
        dd = h * u(0.6, 0.9)
        b.add("frame", fk, sweep(P.superellipse(24, 1, 1, 4), [d / 2, d / 2 + dd], axis="z", sx=[w / 2 * 0.95, w / 4], sy=[h / 2 * 0.95, h / 4], dy=yc))
        b.add("stand", fk, box((w * 0.5, sh, dd * 0.6), (0, sh / 2, d / 2 + dd * 0.4)))


def _loudspeaker(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["box", "tower", "round", "sub"])
    ck = r.choice(["wood", "dark", "paint", "fabric"])
    if kind == "round":
        rr, h = u(0.1, 0.2), u(0.3, 0.9)
        b.add("cabinet", ck, tube((0, 0, 0), (0, h, 0), rr, rr * u(0.7, 1.0), n=32, rings=4))
        b.add("trim", "metal", tube((0, h, 0), (0, h + 0.02, 0), rr * 0.9, n=32, rings=1))
        return
    w, h, d = {"box": (u(0.2, 0.35), u(0.3, 0.5), u(0.2, 0.3)), "tower": (u(0.2, 0.3), u(0.8, 1.1), u(0.25, 0.35)),
               "sub": (u(0.35, 0.5), u(0.35, 0.5), u(0.35, 0.5))}[kind]  # fmt: skip
    y0 = 0.0
    if kind == "tower" and r.random() < 0.6:
        y0 = 0.04
        for sx in (-1, 1):
            for sz in (-1, 1):
                b.add("feet", "metal", cone((sx * w * 0.4, 0.04, sz * d * 0.4), (sx * w * 0.4, 0.0, sz * d * 0.4), 0.02, n=10, tip=0.3))
    b.add("cabinet", ck, box((w, h, d), (0, y0 + h / 2, 0)))
    nd = {"box": 2, "tower": int(r.integers(2, 5)), "sub": 1}[kind]
    sizes = [0.3] + [1.0] * (nd - 1) if nd > 1 else [1.0]
    rmax = min(w * 0.4, h / (nd + 1.5) / 2 * 2)
    total = sum(2 * rmax * s_ + 0.02 for s_ in sizes)
    y = y0 + h - (h - total) / 2
    for s_ in sizes:
        rr = rmax * s_
        y -= rr + 0.01
        z = -d / 2
        b.add("drivers", "dark", tube((0, y, z + 0.01), (0, y, z - 0.005), rr * 0.85, n=28, rings=1), cone((0, y, z - 0.004), (0, y, z - 0.004 - rr * 0.3), rr * 0.3, n=14, tip=0.3))
        b.add("rings", r.choice(["metal", "rubber"]) if "rings" not in b.parts else b.parts["rings"][0], torus((0, y, z - 0.004), rr * 0.9, rr * 0.08, axis="z", n=28, m=8))
        y -= rr + 0.01


def _sofa(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    W, D, hs = u(1.2, 2.2), u(0.7, 0.95), u(0.2, 0.3)
    fk = r.choice(["fabric", "fabric", "paint", "dark"])
    ck = fk if r.random() < 0.5 else "fabric"
    legs = r.random() < 0.7
    y0 = u(0.06, 0.14) if legs else 0.0
    b.add("frame", fk, box((W, hs, D), (0, y0 + hs / 2, 0)))
    bh, bt = u(0.35, 0.55), u(0.15, 0.25)
    b.add("frame", fk, box((W, bh, bt), (0, y0 + hs + bh / 2, D / 2 - bt / 2), R=rot("x", u(0, 0.15))))
    arms = r.choice(["box", "round", "none"], p=[0.5, 0.35, 0.15])
    aw = u(0.1, 0.22) if arms != "none" else 0.0
    ah = u(0.2, 0.35)
    for sx in (-1, 1):
        x = sx * (W / 2 - aw / 2)
        if arms == "box":
            b.add("frame", fk, box((aw, hs + ah, D), (x, y0 + (hs + ah) / 2, 0)))
        elif arms == "round":
            b.add("frame", fk, sweep(P.superellipse(24, aw / 2, (hs + ah) / 2, 3.0), [-D / 2, D / 2 - 0.01], axis="z", dx=x, dy=y0 + (hs + ah) / 2))
    n = int(r.integers(1, 4))
    cw = (W - 2 * aw) / n
    ct = u(0.08, 0.15)
    prof = P.superellipse(24, 1, 1, u(3, 6))
    for i in range(n):
        x = -W / 2 + aw + cw * (i + 0.5)
        b.add("cushions", ck, sweep(prof, [x - cw / 2 + 0.01, x + cw / 2 - 0.01], axis="x", sx=(D - bt) / 2, sy=ct / 2, dx=-bt / 2, dy=y0 + hs + ct / 2))
        if r.random() < 0.7:
            b.add("cushions", ck, sweep(prof, [x - cw / 2 + 0.02, x + cw / 2 - 0.02], axis="x", sx=0.07, sy=bh * 0.4, dx=D / 2 - bt - 0.06, dy=y0 + hs + ct + bh * 0.4))
    if r.random() < 0.25:  # chaise: an L-shape
        sx = r.choice([-1, 1])
        cl = u(0.5, 0.8)
        b.add("frame", fk, box((0.7, hs, cl), (sx * (W / 2 - 0.35), y0 + hs / 2, -D / 2 - cl / 2)))
        b.add("cushions", ck, box((0.66, ct, cl), (sx * (W / 2 - 0.35), y0 + hs + ct / 2, -D / 2 - cl / 2 + 0.02)))
    if legs:
        lk = r.choice(["wood", "metal", "dark"])
        for sx in (-1, 1):
            for sz in (-1, 1):
                b.add("legs", lk, cone((sx * (W / 2 - 0.06), y0, sz * (D / 2 - 0.06)), (sx * (W / 2 - 0.06), 0, sz * (D / 2 - 0.06)), 0.025, n=10, tip=0.6))


def _telephone(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["smart", "smart", "bar", "desk", "flip"])
    bk = r.choice(["metal", "paint", "dark", "white"])
    if kind in ("smart", "bar"):
        h = u(0.8, 1.0)
        w = h * u(0.42, 0.52)
        t = u(0.05, 0.09) if kind == "smart" else u(0.1, 0.16)
        b.add("body", bk, sweep(P.superellipse(32, w / 2, h / 2, u(4, 10)), [-t / 2, t / 2], axis="z", dy=h / 2))
        if kind == "smart":
            b.add("screen", "screen", box((w * 0.9, h * 0.88, 0.004), (0, h / 2, -t / 2 - 0.001)))
            b.add("details", "dark", tube((w * 0.25, h * 0.88, t / 2 - 0.002), (w * 0.25, h * 0.88, t / 2 + 0.012), u(0.03, 0.06), n=16, rings=1))
        else:
            b.add("screen", "screen", box((w * 0.7, h * 0.35, 0.004), (0, h * 0.7, -t / 2 - 0.001)))
            for i in range(4):
                for j in range(3):
                    b.add("keys", "multi" if r.random() < 0.3 else "dark", box((w * 0.2, h * 0.06, 0.01), ((j - 1) * w * 0.27, h * (0.12 + 0.09 * i), -t / 2 - 0.004), n=1))
            b.add("details", "dark", tube((w * 0.35, h, 0), (w * 0.35, h + u(0.1, 0.25), 0), 0.012, n=10))
    elif kind == "flip":
        h, w, t = u(0.4, 0.5), u(0.4, 0.5) * 0.5, u(0.04, 0.07)
        ang = u(0.2, 0.6)
        b.add("body", bk, box((w, h, t), (0, h / 2, 0)))
        b.add("keys", "keys", box((w * 0.85, h * 0.7, 0.004), (0, h * 0.45, -t / 2 - 0.001)))
        b.add("lid", bk, box((w, h, t * 0.8), (0, h * 1.5, 0)))
        b.add("screen", "screen", box((w * 0.8, h * 0.65, 0.004), (0, h * 1.5, -t * 0.4 - 0.001)))
        for name in ("lid", "screen"):
            b.transform_part(name, rot("x", -ang), pivot=(0, h, 0))
    else:  # desk phone: a sloped base with a handset on top
        w, d, h = u(0.5, 0.7), u(0.5, 0.7), u(0.12, 0.2)
        wedge = np.array([[-d / 2, 0.0], [d / 2, 0.0], [d / 2, h], [-d / 2, h * 0.45]])
        b.add("body", bk, P.extrude(wedge, -w / 2, w / 2, axis="x"))
        hl = w * u(0.9, 1.1)
        b.add("handset", bk, sweep(P.superellipse(16, 0.035, 0.03, 3), np.linspace(-hl / 2, hl / 2, 7), axis="x", sy=1 + 0.8 * np.abs(np.linspace(-1, 1, 7)) ** 4, dx=d * 0.25, dy=h + 0.04))
        for i in range(4):
            for j in range(3):
                z, y = -d * 0.3 + 0.06 * i, h * 0.45 + (h * 0.55) * (0.06 * i + d * 0.2) / d
                b.add("keys", "multi", box((0.05, 0.02, 0.04), ((j - 1) * 0.07, y + 0.01, z), R=rot("x", np.arctan2(h * 0.55, d)), n=1))


def _bench(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    W, D, sh = u(1.0, 1.8), u(0.3, 0.5), u(0.4, 0.5)
    sk, fk = r.choice(["wood", "wood", "paint"]), r.choice(["metal", "dark", "wood", "paint"])
    st = 0.04
    if r.random() < 0.6:
        n = int(r.integers(3, 7))
        gap = u(0.01, 0.03)
        sw = (D - gap * (n - 1)) / n
        for i in range(n):
            b.add("seat", sk, box((W, st, sw), (0, sh - st / 2, -D / 2 + sw / 2 + i * (sw + gap))))
    else:
        b.add("seat", sk, box((W, st, D), (0, sh - st / 2, 0)))
    style = r.choice(["frame", "panel", "legs"])
    for sx in (-1, 1):
        x = sx * (W / 2 - u(0.06, 0.15))
        if style == "frame":
            for sz in (-1, 1):
                b.add("frame", fk, box((0.04, sh - st, 0.04), (x, (sh - st) / 2, sz * (D / 2 - 0.04))))
            b.add("frame", fk, box((0.04, 0.04, D - 0.04), (x, u(0.08, 0.2), 0)))
        elif style == "panel":
            b.add("frame", fk, box((0.05, sh - st, D * 0.85), (x, (sh - st) / 2, 0)))
        else:
            for sz in (-1, 1):
                b.add("frame", fk, tube((x + sx * 0.04, 0, sz * (D / 2 - 0.02)), (x, sh - st, sz * (D / 2 - 0.06)), 0.02, n=10))
    back = r.choice(["none", "slats", "solid"], p=[0.4, 0.35, 0.25])
    if back != "none":
        bh = u(0.25, 0.45)
        zb = D / 2 - 0.02
        if back == "slats":
            for i in range(int(r.integers(2, 4))):
                b.add("back", sk, box((W, 0.07, 0.025), (0, sh + 0.08 + i * 0.12, zb)))
            for sx in (-1, 1):
                b.add("back", fk, box((0.04, bh + 0.04, 0.03), (sx * (W / 2 - 0.1), sh + bh / 2, zb + 0.02)))
        else:
            b.add("back", sk, box((W, bh, 0.03), (0, sh + bh / 2 + 0.03, zb)))
        b.transform_part("back", rot("x", u(0.05, 0.25)), pivot=(0, sh, zb))
        if r.random() < 0.5:
            for sx in (-1, 1):
                b.add("arms", fk, box((0.05, 0.03, D * 0.9), (sx * (W / 2 - 0.03), sh + 0.2, 0)), box((0.04, 0.2, 0.04), (sx * (W / 2 - 0.03), sh + 0.1, -D / 2 + 0.06)))


def _cabinet(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    w, h, d = u(0.4, 1.2), u(0.4, 1.8), u(0.3, 0.6)
    ck = r.choice(["wood", "paint", "white", "wood"])
    fk = ck if r.random() < 0.5 else r.choice(["wood", "paint", "white"])
    base = r.choice(["plinth", "legs", "none"])
    y0 = {"plinth": 0.06, "legs": u(0.08, 0.2), "none": 0.0}[base]
    if base == "plinth":
        b.add("base", r.choice([ck, "dark", "wood"]), box((w - 0.04, y0, d - 0.04), (0, y0 / 2, 0.01)))
    elif base == "legs":
        lk = r.choice(["metal", "wood", "dark"])
        for sx in (-1, 1):
            for sz in (-1, 1):
                b.add("legs", lk, tube((sx * (w / 2 - 0.04), 0, sz * (d / 2 - 0.04)), (sx * (w / 2 - 0.04), y0, sz * (d / 2 - 0.04)), 0.018, 0.025, n=10))
    front = r.choice(["doors", "drawers", "mixed", "open"])
    t = 0.02
    if front == "open":  # an open carcass: sides, top, bottom, back and shelves (holes in front)
        b.add("body", ck, box((t, h, d), (-w / 2 + t / 2, y0 + h / 2, 0)), box((t, h, d), (w / 2 - t / 2, y0 + h / 2, 0)))
        b.add("body", ck, box((w, t, d), (0, y0 + h - t / 2, 0)), box((w, t, d), (0, y0 + t / 2, 0)), box((w, h, t), (0, y0 + h / 2, d / 2 - t / 2)))
        ns = int(max(2, h / 0.35))
        for i in range(1, ns):
            b.add("shelves", r.choice([ck, "wood"]) if "shelves" not in b.parts else b.parts["shelves"][0], box((w - 2 * t, t, d - t), (0, y0 + h * i / ns, -t / 2)))
    else:
        b.add("body", ck, box((w, h, d), (0, y0 + h / 2, 0)))
        g = 0.008
        z = -d / 2 - 0.006
        hk = r.choice(["metal", "dark"])
        rows = []
        if front in ("drawers", "mixed"):
            nd = int(r.integers(2, 6)) if front == "drawers" else int(r.integers(1, 3))
            hh = (h if front == "drawers" else h * 0.35) / nd
            rows = [(h - (k + 0.5) * hh, hh) for k in range(nd)]
            for yc, hh_ in rows:
                b.add("fronts", fk, box((w - 2 * g, hh_ - 2 * g, 0.012), (0, y0 + yc, z)))
                b.add("handles", hk, box((min(0.15, w * 0.3), 0.015, 0.02), (0, y0 + yc, z - 0.014), n=1))
        if front in ("doors", "mixed"):
            hd = h if front == "doors" else h * 0.65
            nd = 1 if w < 0.6 else 2
            dw = w / nd
            for k in range(nd):
                x = -w / 2 + dw * (k + 0.5)
                b.add("fronts", fk, box((dw - 2 * g, hd - 2 * g, 0.012), (x, y0 + hd / 2, z)))
                hx = x + (dw / 2 - 0.05) * (1 if k == 0 and nd == 2 else -1) * (-1 if nd == 2 else 1)
                b.add("handles", hk, box((0.015, min(0.15, hd * 0.3), 0.02), (hx, y0 + hd * 0.6, z - 0.014), n=1))
    if r.random() < 0.4:
        b.add("body", ck, box((w + 0.04, 0.025, d + 0.03), (0, y0 + h + 0.0125, -0.01)))


def _bed(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    L, W = u(1.9, 2.2), u(0.9, 1.9)
    lh, fh = u(0.05, 0.18), u(0.15, 0.3)
    wk = r.choice(["wood", "wood", "paint", "fabric"])
    # an open rim of four boards: the mattress rests on it and its underside stays visible
    bt = 0.05
    for sx in (-1, 1):
        b.add("frame", wk, box((bt, fh, L), (sx * (W / 2 - bt / 2), lh + fh / 2, 0)))
    for sz in (-1, 1):
        b.add("frame", wk, box((W - 2 * bt, fh, bt), (0, lh + fh / 2, sz * (L / 2 - bt / 2))))
    for sx in (-1, 1):
        for sz in (-1, 1):
            b.add("frame", wk, box((0.06, lh, 0.06), (sx * (W / 2 - 0.04), lh / 2, sz * (L / 2 - 0.04))))
    mt = u(0.15, 0.25)
    ym = lh + fh + mt / 2
    b.add("mattress", "white", sweep(P.superellipse(24, W / 2 - 0.03, mt / 2, 6), np.linspace(-L / 2 + 0.03, L / 2 - 0.03, 3), axis="z", dy=ym))
    hh = u(0.4, 1.0)
    style = r.choice(["panel", "slats", "round"])
    zh = L / 2 + 0.03
    ytop = lh + fh + hh
    if style == "panel":
        b.add("headboard", wk, box((W + 0.06, ytop, 0.06), (0, ytop / 2, zh)))
    elif style == "round":
        arch = P.superellipse(40, W / 2 + 0.03, hh, 2.5)
        arch = np.concatenate([[[W / 2 + 0.03, 0.0]], arch[arch[:, 1] > 0], [[-W / 2 - 0.03, 0.0]]])
        b.add("headboard", wk, sweep(arch, [zh - 0.03, zh + 0.03], axis="z", dy=lh + fh), box((W + 0.06, lh + fh, 0.06), (0, (lh + fh) / 2, zh)))
    else:
        for sx in (-1, 1):
            b.add("headboard", wk, box((0.07, ytop + 0.05, 0.07), (sx * (W / 2 + 0.0), (ytop + 0.05) / 2, zh)))
        b.add("headboard", wk, box((W, 0.07, 0.05), (0, ytop - 0.035, zh)), box((W, 0.07, 0.05), (0, lh + fh + 0.1, zh)))
        n = int(r.integers(3, 9))
        for i in range(n):
            x = -W / 2 + W * (i + 1) / (n + 1)
            b.add("headboard", wk, box((0.03, hh - 0.1, 0.03), (x, lh + fh + hh / 2 + 0.015, zh)))
    if r.random() < 0.5:
        fb = u(0.1, 0.4)
        b.add("headboard", wk, box((W + 0.06, lh + fh + fb, 0.05), (0, (lh + fh + fb) / 2, -L / 2 - 0.025)))
    np_ = 1 if W < 1.3 else 2
    pk = r.choice(["white", "fabric"])
    for i in range(np_):
        x = 0 if np_ == 1 else (i - 0.5) * W * 0.5
        b.add("pillows", pk, ell((x, ym + mt / 2 + 0.05, L / 2 - 0.25), (min(0.3, W / (2 * np_) * 0.8), 0.06, 0.15), n=20, m=10))
    if r.random() < 0.7:
        bl = L * u(0.5, 0.75)
        b.add("blanket", "fabric", box((W + 0.04, 0.03, bl), (0, ym + mt / 2 + 0.01, -L / 2 + bl / 2 + 0.02)))
        b.add("blanket", "fabric", box((0.02, mt + 0.15, bl), (-W / 2 - 0.03, ym + mt / 2 - (mt + 0.15) / 2, -L / 2 + bl / 2 + 0.02)), box((0.02, mt + 0.15, bl), (W / 2 + 0.03, ym + mt / 2 - (mt + 0.15) / 2, -L / 2 + bl / 2 + 0.02)))


def _bookshelf(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    w, h, d, t = u(0.6, 1.2), u(0.8, 2.0), u(0.25, 0.4), u(0.02, 0.035)
    wk = r.choice(["wood", "wood", "paint", "white"])
    b.add("boards", wk, box((t, h, d), (-w / 2 + t / 2, h / 2, 0)), box((t, h, d), (w / 2 - t / 2, h / 2, 0)))
    b.add("boards", wk, box((w, t, d), (0, h - t / 2, 0)), box((w - 2 * t, t, d), (0, t / 2 + 0.04, 0)))
    if r.random() < 0.5:
        b.add("back", r.choice([wk, "paint", "white"]), box((w - 2 * t, h - t, 0.01), (0, (h - t) / 2, d / 2 - 0.005)))
    n = int(np.clip(round(h / u(0.28, 0.4)), 2, 7))
    ys = np.linspace(0.04 + t, h - t, n + 1)
    shk = wk if r.random() < 0.6 else r.choice(["wood", "paint", "white"])
    for y in ys[1:-1]:
        b.add("shelves", shk, box((w - 2 * t, t, d - 0.01), (0, y, -0.005)))
    div = r.random() < 0.3
    if div:
        b.add("boards", wk, box((t, h - 0.04 - 2 * t, d - 0.01), (0, (h + 0.04) / 2, -0.005)))
    for lo, hi in zip(ys[:-1], ys[1:]):
        if r.random() < 0.35:
            continue
        x = -w / 2 + t + 0.01
        xmax = w / 2 - t - u(0.05, w * 0.5)
        gap = hi - lo - t
        while x < xmax:
            bw = u(0.02, 0.05)
            bh = gap * u(0.6, 0.9)
            if div and abs(x + bw / 2) < t + bw / 2:
                x += 2 * t + bw
                continue
            b.add("books", "multi", box((bw, bh, d * u(0.6, 0.85)), (x + bw / 2, lo + t / 2 + bh / 2, -0.02), n=1))
            x += bw + 0.002


def _guitar(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["acoustic", "acoustic", "electric", "classical", "bass"])
    Rl, Ru = u(0.17, 0.21), u(0.12, 0.15)
    if kind in ("electric", "bass"):
        Rl, Ru = u(0.14, 0.17), u(0.1, 0.13)
    solid = kind in ("electric", "bass")
    cl = np.array([u(-0.015, 0.015) if solid else 0, -u(0.13, 0.16)])
    cu = np.array([u(-0.03, 0.03) if solid else 0, u(0.06, 0.09)])
    n = 64
    th = 2 * np.pi * np.arange(n) / n
    dirs = np.stack([np.cos(th), np.sin(th)], 1)

    def exit_dist(c, R):
        dc = dirs @ c
        return dc + np.sqrt(np.maximum(dc**2 - c @ c + R * R, 0))

    rad = np.maximum(exit_dist(cl, Rl), exit_dist(cu, Ru))
    k = np.array([1, 2, 3, 2, 1], float)
    rad = np.convolve(np.concatenate([rad[-2:], rad, rad[:2]]), k / k.sum(), mode="valid")
    outer = dirs * rad[:, None]
    thick = u(0.08, 0.12) if not solid else u(0.035, 0.05)
    bk = r.choice(["wood", "wood", "paint"])
    if solid:
        b.add("body", bk, P.extrude(outer, -thick / 2, thick / 2, axis="z"))
        for i in range(int(r.integers(1, 4))):
            b.add("bridge", "dark", box((0.07, 0.02, 0.01), (0, -0.05 - 0.04 * i, -thick / 2 - 0.004), n=1))
        for i in range(3):
            b.add("pegs", "metal", tube((0.08 + 0.02 * i, -0.2 + 0.02 * i, -thick / 2 + 0.002), (0.08 + 0.02 * i, -0.2 + 0.02 * i, -thick / 2 - 0.012), 0.01, n=10, rings=1))
    else:
        hr = u(0.04, 0.055)
        inner = dirs * hr
        b.add("body", bk, P.hollow_extrude(outer, inner, -thick / 2, thick / 2, axis="z"))
        b.add("bridge", "dark", box((0.12, 0.025, 0.01), (0, -0.17, -thick / 2 - 0.004), n=1))
        if r.random() < 0.5:
            guard = P.superellipse(20, u(0.035, 0.05), u(0.05, 0.07), 2.0) + (hr + 0.05, -hr * 0.8)
            b.add("pickguard", r.choice(["dark", "paint"]), P.extrude(guard, -thick / 2 - 0.003, -thick / 2 + 0.002, axis="z"))
    ytop_body = cu[1] + Ru
    nl = {"electric": u(0.45, 0.55), "bass": u(0.6, 0.7)}.get(kind, u(0.4, 0.5))
    nw = 0.05 if kind != "classical" else 0.06
    nk = r.choice(["wood", "dark"])
    zf = -thick / 2 + 0.01 if not solid else -thick / 2 + 0.015
    b.add("neck", nk, box((nw, nl, 0.025), (0, ytop_body - 0.03 + nl / 2, zf + 0.0125)))
    hy = ytop_body - 0.03 + nl
    hl = u(0.13, 0.18)
    b.add("head", nk, box((nw * 1.5, hl, 0.018), (0, hy + hl / 2, zf + 0.012)))
    b.transform_part("head", rot("x", u(0.1, 0.3)), pivot=(0, hy, zf))
    ns = 4 if kind == "bass" else 6
    for i in range(ns // 2):
        for sx in (-1, 1):
            p = np.array([sx * nw * 0.75, hy + hl * (0.25 + 0.5 * i / (ns // 2 - 1)), zf + 0.012])
            p = rot("x", 0.2) @ (p - (0, hy, zf)) + (0, hy, zf)
            b.add("pegs", "metal", tube(p, p + (sx * 0.03, 0, 0), 0.006, n=8, rings=1))
    for i in range(ns):
        x = (i - (ns - 1) / 2) * nw * 0.13 * 6 / ns
        b.add("strings", "metal", box((0.0025, hy - (-0.17), 0.0025), (x, (hy - 0.17) / 2, zf - 0.006), n=1))


def _laptop(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    W = u(0.8, 1.0)
    D = W * u(0.62, 0.75)
    t = u(0.02, 0.04)
    sk = r.choice(["metal", "dark", "paint", "white"])
    b.add("shell", sk, box((W, t, D), (0, t / 2, 0)))
    b.add("keyboard", "keys", box((W * 0.85, 0.004, D * 0.42), (0, t + 0.001, D * 0.2)))
    b.add("touchpad", r.choice(["dark", "metal"]), box((W * 0.3, 0.003, D * 0.25), (0, t + 0.001, -D * 0.28), n=1))
    ts = t * u(0.45, 0.8)
    Hs = D * u(0.92, 1.0)
    b.add("lid", sk, box((W, Hs, ts), (0, t + Hs / 2, D / 2 - ts / 2)))
    b.add("screen", "screen", box((W * 0.9, Hs * 0.86, 0.003), (0, t + Hs * 0.52, D / 2 - ts - 0.0015)))
    if r.random() < 0.5:  # a barrel hinge along the back edge
        b.add("lid", sk, tube((-W * 0.35, t, D / 2 - ts / 2), (W * 0.35, t, D / 2 - ts / 2), ts * 0.7, n=14, rings=2))
    tilt = np.radians(u(5, 40))
    for name in ("lid", "screen"):
        b.transform_part(name, rot("x", tilt), pivot=(0, t, D / 2))
    if r.random() < 0.5:  # rubber feet
        for sx in (-1, 1):
            for sz in (-1, 1):
                b.add("feet", "rubber", tube((sx * W * 0.4, 0.0, sz * D * 0.4), (sx * W * 0.4, -0.005, sz * D * 0.4), 0.02, n=10, rings=1))


def _motorcycle(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["sport", "cruiser", "dirt", "scooter"])
    rw = {"sport": u(0.17, 0.2), "cruiser": u(0.17, 0.2), "dirt": u(0.2, 0.23), "scooter": u(0.1, 0.13)}[kind]
    tw = u(0.03, 0.05) if kind != "dirt" else u(0.025, 0.035)
    wb = u(0.6, 0.75) if kind != "cruiser" else u(0.75, 0.85)
    fk = r.choice(["paint", "dark", "metal"])
    zf, zr = -wb / 2, wb / 2
    for z in (zf, zr):
        b.add("tires", "rubber", torus((0, rw, z), rw - tw / 2, tw / 2, axis="x", n=32, m=10))
        b.add("rims", "metal", tube((-tw * 0.3, rw, z), (tw * 0.3, rw, z), rw * 0.25, n=16, rings=1))
        for k in range(int(r.integers(3, 7))):
            a = np.pi * k / 3.0
            b.add("rims", "metal", box((0.008, 2 * (rw - tw * 0.9), 0.012), (0, rw, z), R=rot("x", a + 0.2), n=1))
    yseat = rw * 2 + u(0.12, 0.25) if kind != "cruiser" else rw * 2 + u(0.05, 0.1)
    if kind == "scooter":
        yseat = rw * 2 + u(0.3, 0.4)
    head = np.array([0, yseat + u(0.08, 0.18), zf + u(0.1, 0.16)])
    fr = 0.018
    for sx in (-1, 1):
        b.add("frame", "metal", tube((sx * 0.04, rw, zf), head + (sx * 0.04, 0, 0), fr, n=10, rings=2))
    bar = head + (0, 0.05, 0.04)
    b.add("frame", "metal", tube(bar + (-0.22, 0, 0), bar + (0.22, 0, 0), 0.012, n=10))
    b.add("seat", r.choice(["dark", "fabric"]), sweep(P.superellipse(16, 0.09, 0.03, 3), np.linspace(0.0, zr - 0.05, 5), axis="z", sy=[0.6, 1.0, 1.0, 1.0, 0.7], dy=yseat))
    if kind == "scooter":
        b.add("body", fk, box((0.25, 0.05, wb * 0.55), (0, rw * 1.2, 0.02)))
        b.add("body", fk, box((0.22, yseat - rw * 1.2, 0.12), (0, (yseat + rw * 1.2) / 2, zf + 0.12), R=rot("x", 0.2)))
        b.add("body", fk, ell((0, yseat - 0.08, zr - 0.12), (0.15, 0.1, 0.22), n=20, m=10))
    else:
        b.add("frame", fk, tube(head, (0, rw * 1.3, 0.05), fr * 1.4, n=12), tube((0, yseat, 0.02), (0, rw, zr), fr, n=10))
        b.add("body", fk, ell((0, yseat + 0.04, -0.1), (0.1, 0.07, 0.16), n=20, m=10))  # tank
        b.add("engine", "metal", box((0.2, 0.18, 0.22), (0, rw * 1.15, 0.0)))
        for sx in (-1, 1):
            b.add("engine", "metal", tube((sx * 0.05, rw * 1.15 + 0.09, 0.0), (sx * 0.12, rw * 1.15 + 0.2, -0.05), 0.045, n=14))
        b.add("exhaust", "metal", tube((0.1, rw * 0.8, 0.0), (0.12, rw * 1.1, zr + 0.1), 0.025, 0.035, n=12, rings=3))
        if kind == "sport":
            b.add("body", fk, ell((0, yseat + 0.05, zf + 0.22), (0.13, 0.16, 0.22), n=24, m=12))
        b.add("lights", "light", ell(head + (0, -0.03, -0.06), (0.06, 0.05, 0.04), n=14, m=8))
    if kind == "dirt":
        b.add("body", fk, box((0.1, 0.01, 0.3), (0, rw * 2 + 0.03, zf), R=rot("x", 0.1)))


def _train(b: _Builder) -> None:
    r = b.rng
    u = r.uniform
    kind = r.choice(["highspeed", "loco", "steam"])
    ncar = int(r.integers(1, 4))
    W, H = u(0.14, 0.18), u(0.17, 0.23)
    Lc = u(0.55, 0.8)
    yb = u(0.06, 0.09)
    pk = r.choice(["paint", "white", "metal"])
    prof = P.superellipse(28, 1, 1, u(4, 10))
    gap = 0.03
    z0 = -(ncar * Lc + (ncar - 1) * gap) / 2
    for c in range(ncar):
        za, zb = z0 + c * (Lc + gap), z0 + c * (Lc + gap) + Lc
        lead = c == 0
        if lead and kind == "steam":
            br = H * 0.35
            b.add("body", "dark", tube((0, yb + br + 0.02, za + 0.02), (0, yb + br + 0.02, za + Lc * 0.65), br, n=24, rings=4))
            b.add("body", pk, box((W, H, Lc * 0.3), (0, yb + H / 2, za + Lc * 0.82)))
            b.add("body", "dark", tube((0, yb + 2 * br, za + 0.08), (0, yb + 2 * br + 0.08, za + 0.08), 0.025, 0.035, n=14))
            b.add("body", "dark", P.extrude(np.array([[za - 0.06, yb - 0.04], [za + 0.02, yb - 0.04], [za + 0.02, yb + 0.03]]), -W / 2, W / 2, axis="x"))
            b.add("windows", "glass", box((W + 0.004, H * 0.25, Lc * 0.18), (0, yb + H * 0.7, za + Lc * 0.82), n=1))
        else:
            ts = np.linspace(za, zb, 8)
            sx_, sy_ = np.full(8, W / 2), np.full(8, H / 2)
            if lead and kind == "highspeed":
                nose = Lc * u(0.3, 0.5)
                s = np.clip((ts - za) / nose, 0, 1)
                k = np.sqrt(np.clip(1 - (1 - s) ** 2, 0, 1))
                sx_ *= np.maximum(k, 0.15)
                sy_ *= np.maximum(k ** 1.5, 0.1)
            elif lead:
                sy_[0] *= 0.85
            b.add("body", pk, sweep(prof, ts, axis="z", sx=sx_, sy=sy_, dy=yb + H / 2 - (H / 2 - sy_) * 0.9))
            for sx in (-1, 1):
                b.add("windows", "glass", box((0.004, H * 0.2, Lc * 0.7), (sx * W / 2 * 0.99, yb + H * 0.65, (za + zb) / 2 + (0.06 if lead else 0)), n=1))
            if lead and kind == "loco":
                b.add("windows", "glass", box((W * 0.7, H * 0.2, 0.004), (0, yb + H * 0.65, za - 0.001), n=1))
        for zz in (za + Lc * 0.18, zb - Lc * 0.18):
            b.add("bogies", "dark", box((W * 0.8, yb * 0.6, Lc * 0.22), (0, yb * 0.7, zz)))
            for dz in (-Lc * 0.06, Lc * 0.06):
                b.add("wheels", "metal", tube((-W * 0.45, yb * 0.45, zz + dz), (W * 0.45, yb * 0.45, zz + dz), yb * 0.45, n=14, rings=1))


_FAMILIES: dict[str, tuple[Callable[[_Builder], None], str]] = {
    "airplane": (_airplane, "jets, propeller planes and fighters: lofted fuselage, thin swept wings, tail fin and stabiliser, engines"),
    "bench": (_bench, "long benches: slatted or solid seat, frame/panel/leg supports, optional tilted back and arms"),
    "cabinet": (_cabinet, "boxes on plinths or legs with doors, drawers and handles, or open carcasses with shelves"),
    "car": (_car, "sedans, SUVs, sports cars, pickups and vans: rounded body, glass cabin, torus tyres with hubs"),
    "chair": (_chair, "chairs with 3/4 legs, 5-star or pedestal bases, solid/slatted/framed/round backs, optional arms"),
    "display": (_display, "thin screens with bezels on necks, legs or CRT backs, or bare panels"),
    "lamp": (_lamp, "floor, table, desk and arc lamps: base, thin pole or arm, hollow shade, bulb"),
    "loudspeaker": (_loudspeaker, "box, tower, cylindrical and sub speakers with front drivers and surrounds"),
    "rifle": (_rifle, "long thin rifles: barrel, receiver, stock, grip, magazine, optional scope and bipod"),
    "sofa": (_sofa, "sofas with 1-3 seat cushions, back cushions, box/round/no arms, legs, optional chaise"),
    "table": (_table, "rectangular/round/oval tables with 1/3/4 legs or trestles, aprons, optional shelf"),
    "telephone": (_telephone, "smartphones, bar phones with keypads, flip phones and desk phones with handsets"),
    "vessel": (_vessel, "sailboats, motorboats, ships and rowboats: lofted hull, masts and sails or cabins and funnels"),
    "bed": (_bed, "beds: frame on legs, mattress, panel/slatted/round headboard, optional footboard, pillows, blanket"),
    "bookshelf": (_bookshelf, "open bookshelves with 2-7 shelves, optional back and divider, rows of coloured books"),
    "guitar": (_guitar, "acoustic/classical guitars with a sound hole and electric ones: body, neck, head, pegs, strings"),
    "laptop": (_laptop, "laptops: thin base with keyboard and touchpad, screen lid hinged open at an angle"),
    "motorcycle": (_motorcycle, "sport, cruiser, dirt bikes and scooters: two torus wheels with spokes, fork, frame, tank, seat"),
    "train": (_train, "high-speed, diesel and steam trains of 1-3 cars on bogies with wheels and window bands"),
}


def _check_category(category: str) -> None:
    if category not in _FAMILIES:
        raise ValueError(f"unknown procedural category {category!r}; expected one of {', '.join(CATEGORIES)}")


def shape_seed(category: str, index: int, seed: int = 0) -> int:
    """The stable integer seed of a shape: crc32 of the category name mixed with index and seed."""
    return int(np.random.SeedSequence([zlib.crc32(category.encode("utf-8")), int(index), int(seed)]).generate_state(1)[0])


def make_shape(category: str, index: int, seed: int = 0) -> Mesh:
    """Build one procedural shape, deterministically from ``(category, index, seed)``.

    Args:
        category: one of :data:`CATEGORIES`.
        index: instance number (>= 0) within the family.
        seed: dataset-wide seed; a different seed gives a different instance set.
    Returns:
        A :class:`~datagen.meshdata.Mesh` in the ShapeNet object frame (y up,
        front towards -z), not normalised but roughly unit-sized, with one
        :class:`~datagen.meshdata.MeshPart` per material; vertices (n, 3)
        float64, faces (m, 3) int64, uv (n, 2) float64 in [0, 1] (OBJ v
        convention), vertex_colors (n, 3) float32 or None, texture (h, w, 3)
        uint8 or None. ``source`` is ``"procedural/<category>/<index>/<seed>"``.
    Raises:
        ValueError: unknown category or negative index.
    """
    _check_category(category)
    if int(index) != index or index < 0:
        raise ValueError(f"make_shape: index must be a non-negative integer, got {index!r}")
    rng = np.random.default_rng(shape_seed(category, index, seed))
    b = _Builder(rng)
    _FAMILIES[category][0](b)
    parts = _materialise(b)
    return Mesh(parts=parts, source=f"procedural/{category}/{int(index)}/{int(seed)}")


def describe(category: str) -> str:
    """One-line description of a category's parametric family."""
    _check_category(category)
    return _FAMILIES[category][1]


# --------------------------------------------------------------------------- preview


def _sample_preview(mesh: Mesh, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-weighted surface samples for previews: xyz (n, 3), unit normals (n, 3), rgb (n, 3) in [0, 1]."""
    rng = np.random.default_rng(seed)
    tri, nrm, col_src = [], [], []
    for pi, p in enumerate(mesh.parts):
        a, b_, c = (p.vertices[p.faces[:, k]] for k in range(3))
        cr = np.cross(b_ - a, c - a)
        tri.append(np.stack([a, b_, c], 1))
        nrm.append(cr)
        col_src.append(np.full(len(p.faces), pi))
    T = np.concatenate(tri)
    N = np.concatenate(nrm)
    owner = np.concatenate(col_src)
    area = np.linalg.norm(N, axis=1)
    fi = rng.choice(len(T), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    xyz = np.einsum("nk,nkd->nd", w, T[fi])
    nn = N[fi] / np.maximum(area[fi], 1e-30)[:, None]
    rgb = np.zeros((n, 3))
    offs = np.cumsum([0] + [len(p.faces) for p in mesh.parts])
    for pi, p in enumerate(mesh.parts):
        sel = owner[fi] == pi
        if not sel.any():
            continue
        lf = fi[sel] - offs[pi]
        ws = w[sel]
        f = p.faces[lf]
        if p.texture is not None and p.uv is not None:
            uv = np.einsum("nk,nkd->nd", ws, p.uv[f])
            h, wd = p.texture.shape[:2]
            col = np.clip((uv[:, 0] * wd).astype(int), 0, wd - 1)
            row = np.clip(((1 - uv[:, 1]) * h).astype(int), 0, h - 1)
            rgb[sel] = p.texture[row, col] / 255.0 * p.color
        elif p.vertex_colors is not None:
            rgb[sel] = np.einsum("nk,nkd->nd", ws, p.vertex_colors[f])
        else:
            rgb[sel] = p.color
    return xyz, nn, rgb


def _fill_see_through(depth: np.ndarray, index: np.ndarray, tol: float = 0.001) -> np.ndarray:
    """Preview-only clean-up of a point projection: (H, W) depth and index -> (H, W) index.

    A pixel that is empty with at least 5 of its 8 neighbours filled, or lies
    more than ``tol`` behind its nearest neighbour, takes that neighbour's point.
    """
    H, W = depth.shape
    d = np.where(depth > 0, depth, np.inf)
    pad = np.pad(d, 1, constant_values=np.inf)
    ipad = np.pad(index, 1, constant_values=-1)
    best = np.full((H, W), np.inf)
    best_i = np.full((H, W), -1, dtype=np.int64)
    count = np.zeros((H, W), dtype=int)
    for dy in range(3):
        for dx in range(3):
            if dy == 1 and dx == 1:
                continue
            nd = pad[dy : dy + H, dx : dx + W]
            ni = ipad[dy : dy + H, dx : dx + W]
            count += np.isfinite(nd)
            closer = nd < best
            best[closer] = nd[closer]
            best_i[closer] = ni[closer]
    empty = ~np.isfinite(d)
    fix = (empty & (count >= 5)) | (~empty & (d > best + tol))
    out = index.copy()
    out[fix] = best_i[fix]
    return out


def preview(mesh: Mesh, size: int = 128, n_points: int = 100000, eye=(-0.9, 0.7, -1.3)) -> np.ndarray:
    """(size, size, 3) uint8 quick point-projection preview from a 3/4 front view, Lambert-shaded.

    The mesh is normalised (bounding-box centre to the origin, unit diagonal)
    and viewed from ``eye`` (scaled to the standard camera distance).
    """
    from . import camera, projection

    xyz, nrm, rgb = _sample_preview(mesh, n_points)
    lo, hi = xyz.min(0), xyz.max(0)
    xyz = (xyz - (lo + hi) / 2) / max(np.linalg.norm(hi - lo), 1e-12)
    eye = np.asarray(eye, dtype=np.float64)
    eye = eye / np.linalg.norm(eye) * camera.CAMERA_DISTANCE
    front = np.einsum("nd,nd->n", nrm, eye[None] - xyz) > 0  # outward normals: cull back faces
    xyz, nrm, rgb = xyz[front], nrm[front], rgb[front]
    E = camera.look_at(eye)[None]
    K = camera.intrinsics(size)
    depth, idx = projection.project_points(xyz, K, E, size, size, U=1)
    idx = _fill_see_through(depth[0], idx[0])
    light = np.array([-0.3, 0.9, -0.6])
    light /= np.linalg.norm(light)
    lam = np.clip(nrm @ light, 0, 1)
    shaded = rgb * (0.45 + 0.55 * lam[:, None])
    img = projection.gather(idx, shaded, fill=1.0)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def contact_sheet(path, categories=CATEGORIES, per_category: int = 4, size: int = 128, seed: int = 0) -> None:
    """Write a PNG grid: one row per category, ``per_category`` instances (index 0..), labelled."""
    from PIL import Image, ImageDraw

    cats = list(categories)
    for c in cats:
        _check_category(c)
    label_w = 90
    sheet = Image.new("RGB", (label_w + per_category * size, len(cats) * size), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for row, c in enumerate(cats):
        draw.text((4, row * size + size // 2 - 6), c, fill=(0, 0, 0))
        for k in range(per_category):
            img = preview(make_shape(c, k, seed), size)
            sheet.paste(Image.fromarray(img), (label_w + k * size, row * size))
    sheet.save(path)
    log.info("contact sheet of %d categories written to %s", len(cats), path)


def _main(argv=None) -> int:
    import argparse
    import time

    ap = argparse.ArgumentParser(prog="python -m datagen.procedural", description=__doc__.splitlines()[0])
    ap.add_argument("--sheet", help="write a contact sheet PNG to this path")
    ap.add_argument("--per-category", type=int, default=4)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--categories", nargs="*", default=list(CATEGORIES))
    ap.add_argument("--time", action="store_true", help="time make_shape per category (20 instances each)")
    args = ap.parse_args(argv)
    if args.time:
        for c in args.categories:
            t0 = time.perf_counter()
            faces = [make_shape(c, i, args.seed).n_faces for i in range(20)]
            dt = (time.perf_counter() - t0) / 20 * 1000
            print(f"{c:12s} {dt:6.2f} ms/shape  faces {min(faces)}-{max(faces)}")
    if args.sheet:
        contact_sheet(args.sheet, args.categories, args.per_category, args.size, args.seed)
        print(args.sheet)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
