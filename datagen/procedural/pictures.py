"""Pictures of shapes: a quick Lambert-shaded point preview (through :mod:`common.pointview`)
and a labelled contact sheet of the library, also from the command line
(``python -m datagen.procedural --sheet OUT.png``)."""

from __future__ import annotations

import logging

import numpy as np

from ..mesh.meshdata import Mesh
from .library import CATEGORIES, _check_category, make_shape

log = logging.getLogger(__package__)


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


def preview(mesh: Mesh, size: int = 128, n_points: int = 100000, eye=(-0.9, 0.7, -1.3)) -> np.ndarray:
    """(size, size, 3) uint8 quick point-projection preview from a 3/4 front view, Lambert-shaded.

    The mesh is normalised (bounding-box centre to the origin, unit diagonal)
    and viewed from ``eye`` (scaled to the standard camera distance).
    """
    from common import camera, pointview

    xyz, nrm, rgb = _sample_preview(mesh, n_points)
    lo, hi = xyz.min(0), xyz.max(0)
    xyz = (xyz - (lo + hi) / 2) / max(np.linalg.norm(hi - lo), 1e-12)
    eye = np.asarray(eye, dtype=np.float64)
    eye = eye / np.linalg.norm(eye) * camera.CAMERA_DISTANCE
    front = np.einsum("nd,nd->n", nrm, eye[None] - xyz) > 0  # outward normals: cull back faces
    xyz, nrm, rgb = xyz[front], nrm[front], rgb[front]
    light = np.array([-0.3, 0.9, -0.6])
    light /= np.linalg.norm(light)
    lam = np.clip(nrm @ light, 0, 1)
    shaded = (np.clip(rgb * (0.45 + 0.55 * lam[:, None]), 0, 1) * 255).astype(np.uint8)
    return pointview.render_points(xyz, camera.look_at(eye), size, colors=shaded, fill_holes=True)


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
    from common.files import atomic_path

    with atomic_path(path) as tmp:
        sheet.save(tmp)
    log.info("contact sheet of %d categories written to %s", len(cats), path)


def _main(argv=None) -> int:
    import argparse
    import time

    from .. import procedural

    ap = argparse.ArgumentParser(prog="python -m datagen.procedural", description=procedural.__doc__.splitlines()[0])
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

