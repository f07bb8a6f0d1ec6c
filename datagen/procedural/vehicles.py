"""Vehicle families: airplane, car, vessel, motorcycle, train (y up, front towards -z)."""

from __future__ import annotations

import numpy as np

from . import primitives as P
from .primitives import box, cone, rot, sweep, torus, tube
from .primitives import ellipsoid as ell
from .builder import _Builder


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

