"""Furniture families: chair, table, sofa, bench, cabinet, bed, bookshelf (y up, front towards -z)."""

from __future__ import annotations

import numpy as np

from . import primitives as P
from .primitives import box, cone, rot, sweep, tube
from .primitives import ellipsoid as ell
from .builder import _Builder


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

