"""Long hand-held families: rifle, guitar (y up, front towards -z)."""

from __future__ import annotations

import numpy as np

from . import primitives as P
from .primitives import box, rot, tube
from .builder import _Builder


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

