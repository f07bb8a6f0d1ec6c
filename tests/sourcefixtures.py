"""Tiny copies of the ShapeNetCore v1/v2 and Pix3D folder layouts, for tests.

Every model is a small textured box written as OBJ text (two materials: one
with a texture image, one plain colour), so the files load with a real OBJ/MTL
reader. The layouts follow the real datasets:

ShapeNetCore v2::

    <root>/taxonomy.json                      (optional)
    <root>/<synset>/<id>/models/model_normalized.obj
    <root>/<synset>/<id>/models/model_normalized.mtl   (map_Kd ../images/texture0.jpg)
    <root>/<synset>/<id>/models/model_normalized.json  (min, max, centroid, numVertices)
    <root>/<synset>/<id>/images/texture0.jpg

ShapeNetCore v1::

    <root>/<synset>/<id>/model.obj, model.mtl, texture0.jpg   (texture beside the OBJ)

Pix3D::

    <root>/pix3d.json
    <root>/img/<category>/NNNN.png, <root>/mask/<category>/NNNN.png
    <root>/model/<category>/<name>/model.obj (+ model.mtl, texture.png)

Each builder also leaves a stray file and an empty model folder, and returns a
dict that says what it wrote, so tests know the right answer.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
from PIL import Image

from datagen.sources import SYNSET_NAMES

#: Synsets the ShapeNet fixtures create by default: chair, airplane and one
#: synset id that is in no built-in table.
DEFAULT_SYNSETS = ("03001627", "02691156", "09999999")
UNKNOWN_SYNSET = "09999999"
TAXONOMY_NAMES = {
    "03001627": "chair",
    "02691156": "airplane,aeroplane,plane",
    "09999999": "widget,gizmo",
}

_BOX_FACES = [  # (vertex indices, 1-based), two triangles per side, counter-clockwise seen from outside
    (1, 3, 2), (1, 4, 3),  # -z
    (5, 7, 8), (5, 6, 7),  # +z
    (1, 6, 5), (1, 2, 6),  # -y
    (4, 7, 3), (4, 8, 7),  # +y
    (1, 8, 4), (1, 5, 8),  # -x
    (2, 7, 6), (2, 3, 7),  # +x
]


def model_id(synset: str, index: int, seed: int = 0) -> str:
    """A 32-hex-digit model id like ShapeNet's."""
    return hashlib.sha256(f"{synset}-{index}-{seed}".encode()).hexdigest()[:32]


def box_obj(size=(1.0, 0.5, 0.25), mtllib: str = "model.mtl") -> str:
    """OBJ text of an axis-aligned box centred at the origin, 12 triangles.

    The first 6 triangles (the -z and +z sides and -y) use material
    ``textured`` (with texture coordinates), the other 6 use ``plain``.
    """
    sx, sy, sz = (s / 2.0 for s in size)
    verts = [(-sx, -sy, -sz), (sx, -sy, -sz), (sx, sy, -sz), (-sx, sy, -sz),
             (-sx, -sy, sz), (sx, -sy, sz), (sx, sy, sz), (-sx, sy, sz)]
    lines = [f"# box {size}", f"mtllib {mtllib}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1"]
    lines.append("usemtl textured")
    uv = [1, 2, 3]
    for a, b, c in _BOX_FACES[:6]:
        lines.append(f"f {a}/{uv[0]} {b}/{uv[1]} {c}/{uv[2]}")
        uv = [1, 3, 4] if uv == [1, 2, 3] else [1, 2, 3]
    lines.append("usemtl plain")
    for a, b, c in _BOX_FACES[6:]:
        lines.append(f"f {a} {b} {c}")
    return "\n".join(lines) + "\n"


def box_mtl(texture_ref: str) -> str:
    """MTL text: ``textured`` (map_Kd ``texture_ref``) and ``plain`` (red Kd)."""
    return (
        "newmtl textured\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\n"
        f"map_Kd {texture_ref}\n\n"
        "newmtl plain\nKa 0 0 0\nKd 0.8 0.1 0.1\nKs 0 0 0\nd 1\nillum 1\n"
    )


def write_texture(path: Path, seed: int = 0, size: int = 8, fmt: str | None = None) -> None:
    """A small 2 x 2-block checker image (RGB)."""
    rng = np.random.default_rng(seed)
    a, b = rng.integers(0, 256, size=(2, 3), dtype=np.uint8)
    yy, xx = np.mgrid[:size, :size]
    img = np.where(((yy * 2 // size + xx * 2 // size) % 2 == 0)[..., None], a, b).astype(np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path, format=fmt)


def _box_size(i: int) -> tuple[float, float, float]:
    return (1.0 + 0.1 * i, 0.5 + 0.05 * i, 0.25 + 0.02 * i)


def _write_taxonomy(root: Path, synsets) -> None:
    recs = [{"synsetId": s, "name": TAXONOMY_NAMES.get(s, SYNSET_NAMES.get(s, s)), "children": [],
             "numInstances": 0} for s in synsets]
    (root / "taxonomy.json").write_text(json.dumps(recs), encoding="utf-8")


def _shapenet_tree(root, synsets, models_per_synset: int, seed: int, with_taxonomy: bool, write_model,
                   write_empty, stray_name: str) -> dict:
    """A ShapeNetCore-like tree: ``write_model(folder, model_id, i)`` per model, one model folder
    without a mesh (``write_empty(folder)``), two stray files, the taxonomy if asked for."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    keys = []
    for s in synsets:
        for i in range(models_per_synset):
            mid = model_id(s, i, seed)
            write_model(root / s / mid, mid, i)
            keys.append(f"{s}/{mid}")
    empty = f"{synsets[0]}/{model_id(synsets[0], 999, seed)}"
    write_empty(root / empty)
    stray = [root / "README.txt", root / synsets[0] / stray_name]
    for p in stray:
        p.write_text("not a model\n", encoding="utf-8")
    if with_taxonomy:
        _write_taxonomy(root, synsets)
    return {"keys": sorted(keys), "empty": empty, "stray": [str(p) for p in stray], "root": str(root)}


def make_shapenet_v2(root, with_taxonomy: bool = True, synsets=DEFAULT_SYNSETS,
                     models_per_synset: int = 3, seed: int = 0) -> dict:
    """Write a ShapeNetCore v2 tree under ``root``.

    Returns ``{"keys": sorted model keys with a mesh, "empty": key of a model
    folder with no mesh, "stray": [stray file paths], "root": root}``.
    """

    def model(mdir, mid, i):
        (mdir / "models").mkdir(parents=True)
        size = _box_size(i)
        (mdir / "models" / "model_normalized.obj").write_text(
            box_obj(size, "model_normalized.mtl"), encoding="utf-8")
        (mdir / "models" / "model_normalized.mtl").write_text(
            box_mtl("../images/texture0.jpg"), encoding="utf-8")
        half = [x / 2 for x in size]
        (mdir / "models" / "model_normalized.json").write_text(json.dumps({
            "max": half, "min": [-x for x in half], "centroid": [0.0, 0.0, 0.0],
            "id": mid, "numVertices": 8}), encoding="utf-8")
        write_texture(mdir / "images" / "texture0.jpg", seed=i, fmt="JPEG")

    return _shapenet_tree(root, synsets, models_per_synset, seed, with_taxonomy, model,
                          lambda folder: (folder / "models").mkdir(parents=True), "notes.txt")


def make_shapenet_v1(root, with_taxonomy: bool = False, synsets=DEFAULT_SYNSETS,
                     models_per_synset: int = 3, seed: int = 0) -> dict:
    """Write a ShapeNetCore v1 tree under ``root`` (``model.obj`` + ``model.mtl`` + texture beside).

    Returns the same kind of dict as :func:`make_shapenet_v2`.
    """

    def model(mdir, mid, i):
        mdir.mkdir(parents=True)
        (mdir / "model.obj").write_text(box_obj(_box_size(i), "model.mtl"), encoding="utf-8")
        (mdir / "model.mtl").write_text(box_mtl("texture0.jpg"), encoding="utf-8")
        write_texture(mdir / "texture0.jpg", seed=i, fmt="JPEG")

    def empty(folder):
        folder.mkdir(parents=True)
        (folder / "model.mtl").write_text(box_mtl("texture0.jpg"), encoding="utf-8")

    return _shapenet_tree(root, synsets, models_per_synset, seed, with_taxonomy, model, empty, ".DS_Store")


#: The Pix3D fixture's records: (category, model name, truncated, occluded, slightly_occluded).
PIX3D_RECORDS = [
    ("chair", "IKEA_JULES_1", False, False, False),
    ("chair", "IKEA_JULES_1", True, False, False),
    ("chair", "IKEA_MARKUS", False, True, False),
    ("chair", "IKEA_MARKUS", False, False, True),
    ("sofa", "IKEA_EKTORP_1", False, False, False),
    ("table", "IKEA_LACK_1", False, False, False),
    ("table", "IKEA_LACK_1", True, True, False),
    ("bed", "IKEA_MALM_2", False, False, False),
    ("desk", "IKEA_MICKE_1", False, False, False),
    ("wardrobe", "IKEA_PAX_1", False, True, True),
]


def make_pix3d(root, image_size=(24, 16)) -> dict:
    """Write a Pix3D tree under ``root`` with the records of :data:`PIX3D_RECORDS`.

    Images are ``img/<cat>/NNNN.png`` (numbered per category from 0001, like
    Pix3D), masks ``mask/<cat>/NNNN.png``, models
    ``model/<cat>/<name>/model.obj``. Returns ``{"records": the JSON records,
    "kept": keys of the records that are neither truncated nor occluded,
    "kept_strict": the same without slightly occluded ones, "root": root}``.
    """
    root = Path(root)
    w, h = image_size
    records, kept, kept_strict = [], [], []
    counter: dict[str, int] = {}
    for i, (cat, name, trunc, occ, slight) in enumerate(PIX3D_RECORDS):
        counter[cat] = counter.get(cat, 0) + 1
        stem = f"{counter[cat]:04d}"
        img_rel, mask_rel = f"img/{cat}/{stem}.png", f"mask/{cat}/{stem}.png"
        model_rel = f"model/{cat}/{name}/model.obj"
        write_texture(root / img_rel, seed=i, size=max(w, h))
        Image.open(root / img_rel).crop((0, 0, w, h)).save(root / img_rel)  # the photo is w x h, as its mask
        m = np.zeros((h, w), dtype=np.uint8)
        m[h // 4: 3 * h // 4, w // 4: 3 * w // 4] = 255
        (root / mask_rel).parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(m).save(root / mask_rel)
        mdir = root / "model" / cat / name
        if not (mdir / "model.obj").exists():
            mdir.mkdir(parents=True, exist_ok=True)
            (mdir / "model.obj").write_text(box_obj(_box_size(i % 3), "model.mtl"), encoding="utf-8")
            (mdir / "model.mtl").write_text(box_mtl("texture.png"), encoding="utf-8")
            write_texture(mdir / "texture.png", seed=i)
        records.append({
            "img": img_rel, "category": cat, "img_size": [w, h],
            "2d_keypoints": [[[1.0, 2.0], [3.0, 4.0]]], "mask": mask_rel, "img_source": "ikea",
            "model": model_rel, "model_raw": f"model/{cat}/{name}/model.obj", "model_source": "IKEA",
            "rot_mat": np.eye(3).tolist(), "trans_mat": [0.0, 0.0, 2.5], "focal_length": 35.0,
            "cam_position": [0.0, 0.5, 2.5], "inplane_rotation": 0.1 * i,
            "truncated": trunc, "occluded": occ, "slightly_occluded": slight,
            "bbox": [w // 4, h // 4, 3 * w // 4, 3 * h // 4], "voxel": f"model/{cat}/{name}/voxel.mat",
        })
        key = f"pix3d/{cat}/{name}/{stem}"
        if not trunc and not occ:
            kept.append(key)
            if not slight:
                kept_strict.append(key)
    (root / "pix3d.json").write_text(json.dumps(records), encoding="utf-8")
    (root / "README.md").write_text("stray file\n", encoding="utf-8")
    return {"records": records, "kept": sorted(kept), "kept_strict": sorted(kept_strict), "root": str(root)}
