"""Device families: display, loudspeaker, telephone, laptop, lamp (y up, front towards -z)."""

from __future__ import annotations

import numpy as np

from . import primitives as P
from .primitives import box, cone, rot, sweep, torus, tube
from .primitives import ellipsoid as ell
from .builder import _Builder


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

