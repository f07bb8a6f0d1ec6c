"""Fidelity of a rendered row against an independent ray cast (the targets of docs/DESIGN.md).

The build's own check (``datagen.render``) measures the maps against Mitsuba
ray casts. This module is the independent referee used by ``bench/fidelity.py``
and the real-mesh tests: it casts rays with Embree through trimesh (the
``embreex`` package) through the pixel centres of the shard's own ``K`` and
extrinsics (:func:`common.camera.pixel_rays`: OpenCV axes, ``x_cam = R x + t``,
pixel centres at ``(u + 0.5, v + 0.5)``; ``tests/datagen/test_camera.py`` checks
those rays against ``K^-1``), takes depth as camera z, and reports the worst view
of every figure.

The fixed views follow the row's edge rule (``gt.fixed_edges``, docs/DESIGN.md "What a map
means at an edge"): under ``coverage`` a fixed-view pixel is object when any of 4 x 4 rays
through it hits (the rays through the centres ``((i + 0.5) / 4, (j + 0.5) / 4)`` of a 4 x 4
grid over the pixel, built here from ``K^-1``; :func:`coverage`), under ``centre`` when the
centre ray hits. Depth is compared where the centre ray hits, under either rule.

Figures (worst over views):

- ``rgb_mask_iou``: IoU of ``mask`` and the ray-cast hit mask of the input views.
- ``coord_mask_iou``: the same for ``coord_mask``.
- ``coord_mean_error``: mean distance between ``coord`` and the ray's hit point over
  the pixels both mark.
- ``fixed_mask_iou``: IoU of ``view_depth > 0`` and the exact silhouette of the row's rule
  (fixed views): the supersampled coverage (:func:`coverage`), or the centre-ray hit mask.
- ``depth_median_error``: median |view_depth - ray z| over the pixels both mark (fixed views;
  the centre ray's hits).
- ``depth_off_fraction``: share of the centre ray's object pixels of a fixed view where
  ``view_depth`` is empty or off by more than 0.02.
- ``depth_mask_iou`` (no target): IoU of ``view_depth > 0`` and the centre-ray hit mask.
- ``points_off_surface``: largest distance of a sample of the stored points to the mesh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common import camera
from ..settings import FIXED_EDGE_RULES
from .edges import subpixel_offsets

#: Target of every figure: (comparison, bound). ">=" figures must reach the bound, "<=" stay under it.
TARGETS: dict[str, tuple[str, float]] = {
    "rgb_mask_iou": (">=", 0.98),
    "coord_mask_iou": (">=", 0.98),
    "coord_mean_error": ("<=", 0.0045),
    "fixed_mask_iou": (">=", 0.98),
    "depth_median_error": ("<=", 0.003),
    "depth_off_fraction": ("<=", 0.02),
    "points_off_surface": ("<=", 1e-4),
}
#: A fixed-view depth pixel further than this from the ray's depth is off.
DEPTH_OFF = 0.02


def _trimesh_of(mesh):
    """One trimesh.Trimesh of all parts of a datagen Mesh (object frame)."""
    import trimesh

    verts, faces, n = [], [], 0
    for p in mesh.parts:
        f = np.asarray(p.faces, dtype=np.int64)
        if not len(f):
            continue
        verts.append(np.asarray(p.vertices, dtype=np.float64))
        faces.append(f + n)
        n += len(p.vertices)
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)


def reference(tm, K: np.ndarray, extrinsics: np.ndarray, res: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Embree ray cast: depth (V, H, W) camera z (0 where empty), hit (V, H, W), position (V, H, W, 3)."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    caster = RayMeshIntersector(tm)
    V = len(extrinsics)
    depth = np.zeros((V, res * res), np.float64)
    hit = np.zeros((V, res * res), bool)
    pos = np.zeros((V, res * res, 3), np.float64)
    for i, E in enumerate(np.asarray(extrinsics, np.float64)):
        o, d = camera.pixel_rays(E, K, res, res)
        loc, ray, _ = caster.intersects_location(np.broadcast_to(o, d.shape), d, multiple_hits=False)
        hit[i, ray] = True
        pos[i, ray] = loc
        depth[i, ray] = loc @ E[2, :3] + E[2, 3]
    return depth.reshape(V, res, res), hit.reshape(V, res, res), pos.reshape(V, res, res, 3)


def coverage(tm, K: np.ndarray, extrinsics: np.ndarray, res: int, rays: int = 4,
             centre_hit: np.ndarray | None = None) -> np.ndarray:
    """(V, H, W) bool: pixels of which any of ``rays`` x ``rays`` rays hits ``tm`` (Embree).

    The rays go through the points ``(col + (i + 0.5) / rays, row + (j + 0.5) / rays)``
    (:func:`common.camera.pixel_rays_at` with :func:`~datagen.groundtruth.edges.subpixel_offsets`). ``centre_hit`` (V, H, W), the centre rays'
    hits when known: those pixels are covered and are not cast again. The others are cast
    where the projected bounding box of some triangle overlaps them (:func:`_touched`, a
    superset of the pixels any ray can hit), so a part between the centres of all its pixels
    is found too.
    """
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    caster = RayMeshIntersector(tm)
    K = np.asarray(K, np.float64)
    offs = subpixel_offsets(rays)
    m = len(offs)
    V = len(extrinsics)
    out = np.zeros((V, res, res), bool) if centre_hit is None else np.asarray(centre_hit, bool).copy()
    tri = np.asarray(tm.vertices, np.float64)[np.asarray(tm.faces, np.int64)]  # (F, 3, 3)
    for i, E in enumerate(np.asarray(extrinsics, np.float64)):
        rows, cols = np.nonzero(~out[i] & _touched(tri, K, E, res))
        if not len(rows):
            continue
        o, d = camera.pixel_rays_at(E, K, np.repeat(rows, m), np.repeat(cols, m),
                                    offsets=np.tile(offs, (len(rows), 1)))
        hit = np.asarray(caster.intersects_any(np.broadcast_to(o, d.shape), d), bool)
        out[i, rows, cols] = hit.reshape(len(rows), m).any(1)
    return out


def _touched(tri: np.ndarray, K: np.ndarray, E: np.ndarray, res: int) -> np.ndarray:
    """(res, res) bool: pixels that the image-plane bounding box of some triangle ``tri``
    (F, 3, 3) overlaps in view ``E`` (every pixel where a triangle reaches behind the camera)."""
    cam = tri @ E[:3, :3].T + E[:3, 3]
    z = cam[..., 2]
    if not (z > 1e-9).all():
        return np.ones((res, res), bool)
    uvw = cam @ K.T
    u, v = uvw[..., 0] / z, uvw[..., 1] / z
    c0, c1 = np.floor(u.min(1)), np.floor(u.max(1))
    r0, r1 = np.floor(v.min(1)), np.floor(v.max(1))
    keep = (c1 >= 0) & (c0 < res) & (r1 >= 0) & (r0 < res)
    c0, c1, r0, r1 = (np.clip(a[keep], 0, res - 1).astype(np.int64) for a in (c0, c1, r0, r1))
    acc = np.zeros((res + 1, res + 1), np.int64)  # 2D difference array of the boxes
    np.add.at(acc, (r0, c0), 1)
    np.add.at(acc, (r0, c1 + 1), -1)
    np.add.at(acc, (r1 + 1, c0), -1)
    np.add.at(acc, (r1 + 1, c1 + 1), 1)
    return acc.cumsum(0).cumsum(1)[:res, :res] > 0


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    inter = (a & b).reshape(len(a), -1).sum(1)
    union = (a | b).reshape(len(a), -1).sum(1)
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def check_row(mesh, row: dict, K: np.ndarray, view_extrinsic: np.ndarray, n_points: int = 512,
              seed: int = 0, fixed_edges: str = "coverage", coverage_rays: int = 4) -> dict:
    """Worst-view figures of one row (arrays without the N axis) against an Embree ray cast.

    Args:
        mesh: the normalised datagen Mesh the row was rendered from.
        row: ``mask``, ``in_extrinsic``, ``coord``, ``coord_mask``, ``view_depth``, ``points``.
        K: (3, 3) intrinsics of the row's resolution. view_extrinsic: (8, 4, 4) fixed views.
        fixed_edges: the rule the row's fixed views were made by (the build's
            ``config.render.gt.fixed_edges``; :func:`fixed_rule`): ``coverage`` (any of
            ``coverage_rays`` x ``coverage_rays`` rays through a pixel hits) or ``centre``.
    Returns:
        figures (see the module docstring), each a float, plus ``per_view`` lists.
    """
    import trimesh

    if fixed_edges not in FIXED_EDGE_RULES:
        raise ValueError(f"fixed_edges must be one of {FIXED_EDGE_RULES}, got {fixed_edges!r}")
    tm = _trimesh_of(mesh)
    res = int(row["mask"].shape[-1])
    n_in = len(row["in_extrinsic"])
    depth, hit, pos = reference(tm, K, np.concatenate([row["in_extrinsic"], view_extrinsic]), res)  # one BVH
    in_hit, in_pos = hit[:n_in], pos[:n_in]
    fx_depth, fx_hit = depth[n_in:], hit[n_in:]

    mask = np.asarray(row["mask"], bool)
    cmask = np.asarray(row["coord_mask"], bool)
    coord = np.asarray(row["coord"], np.float64)
    rgb_iou = _iou(mask, in_hit)
    coord_iou = _iou(cmask, in_hit)
    both = cmask & in_hit
    err = np.linalg.norm(coord - in_pos, axis=-1)
    coord_err = np.array([err[v][both[v]].mean() if both[v].any() else 0.0 for v in range(len(both))])

    vd = np.asarray(row["view_depth"], np.float64)
    dboth = (vd > 0) & fx_hit
    derr = np.abs(vd - fx_depth)
    med = np.array([np.median(derr[v][dboth[v]]) if dboth[v].any() else 0.0 for v in range(len(vd))])
    off = fx_hit & ((vd <= 0) | (derr > DEPTH_OFF))
    off_frac = off.reshape(len(vd), -1).sum(1) / np.maximum(fx_hit.reshape(len(vd), -1).sum(1), 1)
    depth_iou = _iou(vd > 0, fx_hit)
    if fixed_edges == "coverage":
        fixed_iou = _iou(vd > 0, coverage(tm, K, view_extrinsic, res, coverage_rays, centre_hit=fx_hit))
    else:
        fixed_iou = depth_iou

    pts = np.asarray(row["points"])[:, :3].astype(np.float64)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(pts), size=min(n_points, len(pts)), replace=False)
    _, dist, _ = trimesh.proximity.closest_point(tm, pts[pick])

    return {
        "rgb_mask_iou": float(rgb_iou.min()),
        "coord_mask_iou": float(coord_iou.min()),
        "coord_mean_error": float(coord_err.max()),
        "fixed_mask_iou": float(fixed_iou.min()),
        "depth_median_error": float(med.max()),
        "depth_off_fraction": float(off_frac.max()),
        "points_off_surface": float(np.max(dist)),
        "depth_mask_iou": float(depth_iou.min()),
        "per_view": {
            "rgb_mask_iou": [round(float(x), 5) for x in rgb_iou],
            "coord_mask_iou": [round(float(x), 5) for x in coord_iou],
            "coord_mean_error": [round(float(x), 6) for x in coord_err],
            "fixed_mask_iou": [round(float(x), 5) for x in fixed_iou],
            "depth_median_error": [round(float(x), 6) for x in med],
            "depth_off_fraction": [round(float(x), 5) for x in off_frac],
        },
    }


def fixed_rule(gt: dict | None) -> str:
    """The fixed-view edge rule a build's recorded ``config.render.gt`` made its rows by.

    ``coverage`` only where the dense method decided edge pixels by rays (``edge_rays``) and
    ``fixed_edges`` says so; ``centre`` for the raycast method, and for builds whose record
    lacks ``fixed_edges`` (those before the setting). The paper method has no edge rule of
    its own; it is judged here by its recorded setting.
    """
    gt = gt or {}
    rule = gt.get("fixed_edges", "centre")
    method = gt.get("method", "dense")
    if method == "raycast" or (method == "dense" and not gt.get("edge_rays", True)):
        return "centre"
    return rule


def failed_targets(figures: dict) -> list[str]:
    """Names of the figures that miss their target (NaN misses)."""
    bad = []
    for name, (op, bound) in TARGETS.items():
        x = figures.get(name, float("nan"))
        ok = (x >= bound) if op == ">=" else (x <= bound)
        if not ok:
            bad.append(name)
    return bad


def corpus_meshes(root) -> list[tuple[Path, str]]:
    """Every mesh file under ``root`` with what is expected of it: ``"load"``, or ``"refuse: ..."``.

    Expectations come from ``root/PROVENANCE.yaml`` when there is one (its ``files`` entries:
    ``path`` of a file or folder, relative to ``root``, and ``expect``; the longest matching
    path wins); every other file is expected to load.
    """
    import yaml

    from ..mesh import SUPPORTED_SUFFIXES

    root = Path(root)
    table: dict[str, str] = {}
    prov = root / "PROVENANCE.yaml"
    if prov.is_file():
        doc = yaml.safe_load(prov.read_text()) or {}
        entries = doc.get("files", []) if isinstance(doc, dict) else doc
        table = {str(e["path"]).rstrip("/"): str(e.get("expect", "load")) for e in entries if isinstance(e, dict)}
    out = []
    for p in sorted(root.rglob("*")):
        if not (p.is_file() and p.suffix.lower() in SUPPORTED_SUFFIXES):
            continue
        rel = p.relative_to(root).as_posix()
        hits = [k for k in table if rel == k or rel.startswith(k + "/")]
        out.append((p, table[max(hits, key=len)] if hits else "load"))
    return out
