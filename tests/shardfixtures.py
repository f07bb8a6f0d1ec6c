"""A tiny, schema-complete built dataset for tests (no Mitsuba, well under a second).

:func:`make_fake_build` writes ``manifest.yaml`` plus two shards through
:func:`datagen.shards.write_shard`, with every dataset of the shard schema
(docs/DESIGN.md "Shards") holding plausible, mutually consistent content:

* Each model is an analytic shape in the normalised object frame (bounding-box
  diagonal 1, centred): a box (even category index) or an ellipsoid (odd) with
  random aspect ratios, painted with a random base colour and horizontal stripes.
* A dense set of surface points (``DENSE_POINTS``) is projected with
  :func:`datagen.groundtruth.project_points` (U = 50) into the 8 fixed views
  (``view_depth``, ``view_texture``) and into ``views`` seeded random input views;
  the input depth is back-projected through pixel centres into ``coord``
  (float16) / ``coord_mask`` (the paper's way of making coordinate images).
* ``rgb`` is the input-view texture shaded by ``0.3 + 0.7 |n . d|`` (n the
  surface normal, d the viewing direction) on a white background; ``mask`` equals
  ``coord_mask``. ``points`` holds ``STORED_POINTS`` of the dense points
  (xyz, rgb in [0, 1]).

Row i has key ``"<category>/m<seed>-<i>"``, category ``categories[i % len]`` and
split ``splits[i]`` (default: ``"test"`` for every third model, i % 3 == 2,
else ``"train"``). Models 0 .. ceil(n/2)-1 go to ``shard-00000.h5``, the rest to
``shard-00001.h5``. File attributes: ``K``, ``view_extrinsic``, ``resolution``,
``in_views``, ``U`` (plus ``schema_version``, ``rows``, ``complete`` from the writer).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common import camera
from datagen import shards
from common import projection

DENSE_POINTS = 6000
STORED_POINTS = 256
GT_U = 50


def _shape(kind: str, rng: np.random.Generator, n: int):
    """(n, 3) surface points and (n, 3) unit normals of a normalised box or ellipsoid."""
    half = rng.uniform(0.5, 1.0, size=3)
    half = half / (2.0 * np.linalg.norm(half))  # bounding-box diagonal 2|half| = 1
    if kind == "box":
        areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
        axis = rng.choice(3, size=n, p=areas / areas.sum())
        sign = rng.choice([-1.0, 1.0], size=n)
        p = rng.uniform(-1.0, 1.0, size=(n, 3)) * half
        p[np.arange(n), axis] = sign * half[axis]
        normal = np.zeros((n, 3))
        normal[np.arange(n), axis] = sign
        return p, normal
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = d * half
    normal = p / half**2
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return p, normal


def _to_uint8(c: np.ndarray) -> np.ndarray:
    return np.round(np.clip(c, 0.0, 1.0) * 255.0).astype(np.uint8)


def make_model(category_index: int, rng: np.random.Generator, views: int, res: int, K, fixed):
    """One shard row (dict of arrays, no strings) of an analytic model."""
    kind = "box" if category_index % 2 == 0 else "ellipsoid"
    p, normal = _shape(kind, rng, DENSE_POINTS)
    base = rng.uniform(0.3, 1.0, size=3)
    stripe = np.where(np.floor((p[:, 1] + 0.5) * 8) % 2 == 0, 1.0, 0.45)
    colour = (base[None] * stripe[:, None]).astype(np.float32)
    colour8 = _to_uint8(colour)

    view_depth, idx = projection.project_points(p, K, fixed, res, res, U=GT_U)
    view_texture = projection.gather(idx, colour8)

    E_in = camera.random_views(views, rng)
    depth_in, idx_in = projection.project_points(p, K, E_in, res, res, U=GT_U)
    coord = np.stack([camera.coord_image(depth_in[v], K, E_in[v]) for v in range(views)])
    coord_mask = depth_in > 0
    centers = camera.camera_centers(E_in)  # (Vi, 3)
    safe = np.where(idx_in >= 0, idx_in, 0)
    d = centers[:, None, None, :] - p[safe]
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    shade = 0.3 + 0.7 * np.abs(np.sum(normal[safe] * d, axis=-1))
    rgb = _to_uint8(colour[safe] * shade[..., None])
    rgb[~coord_mask] = 255

    keep = rng.choice(DENSE_POINTS, size=STORED_POINTS, replace=False)
    points = np.concatenate([p[keep], colour[keep]], axis=1).astype(np.float32)
    return {
        "rgb": rgb,
        "mask": coord_mask.copy(),
        "in_extrinsic": E_in.astype(np.float32),
        "coord": coord.astype(np.float16),
        "coord_mask": coord_mask,
        "view_depth": view_depth,
        "view_texture": view_texture,
        "points": points,
    }


def make_fake_build(folder, n_models: int = 6, views: int = 2, res: int = 32,
                    categories=("chair", "table"), seed: int = 0, splits=None) -> Path:
    """Write a small built dataset into ``folder`` (created) and return its path.

    Args:
        folder: output folder (created if missing).
        n_models: number of rows. views: input views per model. res: H = W.
        categories: category names, assigned round robin.
        seed: seeds shapes, colours and input views.
        splits: per-model split names (length n_models); default every third
            model (i % 3 == 2) is ``"test"``, the others ``"train"``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if splits is None:
        splits = ["test" if i % 3 == 2 else "train" for i in range(n_models)]
    splits = list(splits)
    if len(splits) != n_models:
        raise ValueError(f"splits has {len(splits)} entries, expected {n_models}")
    rng = np.random.default_rng(seed)
    K = camera.intrinsics(res)
    fixed = camera.fixed_views()
    rows = []
    for i in range(n_models):
        ci = i % len(categories)
        row = make_model(ci, rng, views, res, K, fixed)
        row["key"] = f"{categories[ci]}/m{seed}-{i}"
        row["category"] = categories[ci]
        row["split"] = splits[i]
        rows.append(row)
    attrs = {"K": K, "view_extrinsic": fixed, "resolution": res, "in_views": views, "U": GT_U}
    cut = (n_models + 1) // 2
    parts = [rows[:cut], rows[cut:]] if n_models > 1 else [rows]
    entries = []
    for s, part in enumerate(parts):
        cols = {name: [r[name] for r in part] for name in ("key", "category", "split")}
        for name in shards.REQUIRED:
            if name not in cols:
                cols[name] = np.stack([r[name] for r in part])
        entries.append(shards.write_shard(folder / shards.shard_name(s), cols, attrs))
    manifest = {
        "schema_version": shards.SCHEMA_VERSION,
        "package_version": "test",
        "name": "fake",
        "complete": True,
        "source": {"generator": "tests.shardfixtures.make_fake_build", "seed": seed},
        "config": {"n_models": n_models, "views": views, "resolution": res, "U": GT_U,
                   "dense_points": DENSE_POINTS, "points": STORED_POINTS},
        "conventions": "docs/DESIGN.md",
        "categories": list(categories),
        "splits": {s: splits.count(s) for s in sorted(set(splits))},
        "shards": entries,
        "failures": [],
    }
    shards.write_manifest(folder, manifest)
    return folder


def as_schema_1(folder: Path, lzf: bool = False) -> Path:
    """Rewrite a folder of this schema into the form of schema 1 in place: the manifest's
    ``schema_version`` (and a stage-2 folder's ``stage2_schema_version``) and every shard's
    attribute 1, no ``checksums`` attribute (shards written before the per-dataset checksums),
    with ``lzf=True`` every array dataset recompressed with LZF; the manifest's sha256 and
    sizes follow the files, so that only the schema differs."""
    import h5py
    import yaml

    folder = Path(folder)
    m = yaml.safe_load((folder / shards.MANIFEST).read_text())
    for s in m["shards"]:
        path = folder / s["file"]
        with h5py.File(path, "a") as f:
            del f.attrs[shards.CHECKSUMS_ATTR]
            f.attrs["schema_version"] = 1
            if "stage2_schema_version" in f.attrs:
                f.attrs["stage2_schema_version"] = 1
            for name in list(f.keys()) if lzf else ():
                ds = f[name]
                if ds.ndim >= 2 and ds.compression is not None:
                    data, chunks = ds[()], ds.chunks
                    del f[name]
                    f.create_dataset(name, data=data, chunks=chunks, compression="lzf", fletcher32=True)
        s["sha256"], s["bytes"] = shards.sha256_file(path), path.stat().st_size
    m["schema_version"] = 1
    if "stage2_schema_version" in m:
        m["stage2_schema_version"] = 1
    m.pop("compression", None)
    (folder / shards.MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False, allow_unicode=True))
    return folder
