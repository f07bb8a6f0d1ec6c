"""A Pix3D tree whose photographs are renders with known cameras, for tests.

Laid out as Pix3D is::

    <root>/pix3d.json                       list of records with Pix3D's field names and types
    <root>/img/<category>/<NNNN>.jpg        the photos
    <root>/mask/<category>/<NNNN>.png       their masks (0 / 255)
    <root>/model/<category>/<name>/model.obj (+ model.mtl)

Each model is a procedural shape (:func:`datagen.procedural.make_shape`),
normalised and then written in a frame of its own (``v_file = scale * v + offset``,
so that the build must undo Pix3D's frame). Each photo is an Embree ray cast
through the pixel centres of a known OpenCV camera ``(K, [R | t])`` in the file's
frame, shaded by the part colours over a noisy background; the mask is the set
of pixels whose ray hits. The camera is written into Pix3D's fields by the
inverse of the conventions of :mod:`datagen.sources.pix3d` (``rot_mat = D R``,
``trans_mat = D t``, ``D = diag(-1, -1, 1)``, ``focal_length = f * 32 / W``),
so a build that reads them back right recovers ``(K, [R | t])``.

:func:`make_pix3d_photos` also writes records that must be refused, one per
kind of fault (:data:`BAD_RECORDS`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

#: (category, procedural category, index, model name, file scale, file offset)
MODELS = [
    ("chair", "chair", 0, "IKEA_FIXTURE_CHAIR", 1.6, (0.3, 0.8, -0.2)),
    ("sofa", "sofa", 0, "IKEA_FIXTURE_SOFA", 2.0, (-0.5, 0.4, 0.1)),
    ("bed", "bed", 0, "IKEA_FIXTURE_BED", 2.4, (0.0, 0.6, 0.9)),
]
#: Photos of the good records: (model index, image size (W, H), focal length factor f / W,
#: camera direction from the object (file frame), distance / file scale, aim offset / scale).
PHOTOS = [
    (0, (640, 480), 1.3, (0.6, 0.45, 1.0), 2.4, (0.06, -0.04, 0.0)),
    (0, (512, 640), 1.6, (-1.0, 0.3, 0.5), 2.6, (-0.05, 0.05, 0.02)),
    (1, (640, 480), 1.2, (0.3, 0.35, 1.0), 2.3, (0.0, 0.05, 0.0)),
    (2, (576, 576), 1.4, (1.0, 0.6, 0.6), 2.8, (0.04, 0.0, -0.03)),
]
#: The records that must be skipped by the listing (kind -> what the reason says).
BAD_RECORDS = {
    "missing": "missing files",
    "rotation": "not orthonormal",
    "behind": "behind the camera",
    "nan": "non-finite",
    "outside": "leaves the Pix3D root",
    "non_utf8": "not valid UTF-8",
    "reflection": "reflection",
}
#: Records whose row must fail at build time, with their reason (pixels checked then).
BAD_PHOTOS = {"empty_mask": "the mask is empty", "mask_size": "the mask is"}


def _normalised_shape(proc_category: str, index: int):
    from datagen import mesh as meshlib
    from datagen.procedural import make_shape

    return meshlib.normalise(meshlib.validate_mesh(make_shape(proc_category, index, 0)))


def write_model(folder: Path, mesh, scale: float, offset) -> Path:
    """``model.obj`` + ``model.mtl`` (one Kd material per part) of ``scale * v + offset``."""
    folder.mkdir(parents=True, exist_ok=True)
    obj, mtl, n = ["mtllib model.mtl"], [], 0
    for k, p in enumerate(mesh.parts):
        v = np.asarray(p.vertices) * scale + np.asarray(offset)
        c = np.asarray(p.color, dtype=np.float64)
        mtl += [f"newmtl m{k}", "Kd {:.4f} {:.4f} {:.4f}".format(*c), ""]
        obj += [f"usemtl m{k}"] + [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in v]
        obj += [f"f {a + n + 1} {b + n + 1} {c_ + n + 1}" for a, b, c_ in np.asarray(p.faces)]
        n += len(v)
    (folder / "model.obj").write_text("\n".join(obj) + "\n", encoding="utf-8")
    (folder / "model.mtl").write_text("\n".join(mtl) + "\n", encoding="utf-8")
    return folder / "model.obj"


def file_mesh_arrays(mesh, scale: float, offset):
    """(vertices, faces, face colours) of the whole model in the file's frame."""
    verts, faces, cols, n = [], [], [], 0
    for p in mesh.parts:
        f = np.asarray(p.faces, dtype=np.int64)
        verts.append(np.asarray(p.vertices) * scale + np.asarray(offset))
        faces.append(f + n)
        cols.append(np.repeat(np.asarray(p.color, np.float64)[None], len(f), axis=0))
        n += len(p.vertices)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(cols)


def ray_cast(vertices, faces, K, E, width: int, height: int):
    """Embree hits through the pixel centres of a (W x H) camera: (hit (H, W), face (H, W), normal·ray (H, W))."""
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    tm = trimesh.Trimesh(vertices, faces, process=False)
    v, u = np.mgrid[0:height, 0:width]
    pix = np.stack([u.ravel() + 0.5, v.ravel() + 0.5, np.ones(u.size)], axis=1)
    d = np.linalg.solve(K, pix.T).T @ E[:3, :3]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = -E[:3, :3].T @ E[:3, 3]
    _, ray, tri = RayMeshIntersector(tm).intersects_location(np.broadcast_to(o, d.shape), d, multiple_hits=False)
    hit = np.zeros(u.size, bool)
    face = np.full(u.size, -1, np.int64)
    hit[ray], face[ray] = True, tri
    shade = np.zeros(u.size)
    shade[ray] = np.abs((tm.face_normals[tri] * d[ray]).sum(1))
    return hit.reshape(height, width), face.reshape(height, width), shade.reshape(height, width)


def photo_camera(centre, scale, size, focal_factor, direction, distance, aim):
    """Known OpenCV (K, E) of a photo, file frame: looking at ``centre + scale * aim`` from
    ``distance * scale`` along ``direction``."""
    from common import camera

    W, H = size
    d = np.asarray(direction, np.float64)
    target = np.asarray(centre, np.float64) + scale * np.asarray(aim, np.float64)
    E = camera.look_at(target + distance * scale * d / np.linalg.norm(d), target)
    return camera.pinhole_intrinsics(focal_factor * W, W, H), E


def _render_photo(vertices, faces, colours, K, E, size, seed):
    from PIL import Image

    W, H = size
    hit, face, shade = ray_cast(vertices, faces, K, E, W, H)
    rng = np.random.default_rng(seed)
    small = rng.uniform(40, 220, size=(max(H // 16, 2), max(W // 16, 2), 3)).astype(np.uint8)
    bg = np.asarray(Image.fromarray(small).resize((W, H), Image.BILINEAR)).astype(np.float64)
    bg += rng.normal(0, 8, bg.shape)
    fg = colours[np.maximum(face, 0)] * 255.0 * (0.35 + 0.65 * shade[..., None])
    rgb = np.clip(np.where(hit[..., None], fg, bg), 0, 255).astype(np.uint8)
    return rgb, hit


def _record(cat, stem, size, model_rel, pose, bbox, K, E, ext="jpg") -> dict:
    W, H = size
    centre_cam = -E[:3, :3].T @ E[:3, 3]
    return {
        "img": f"img/{cat}/{stem}.{ext}", "category": cat, "img_size": [int(W), int(H)],
        "2d_keypoints": [[[-1.0, -1.0], [float(W) / 2, float(H) / 2]]],
        "mask": f"mask/{cat}/{stem}.png", "img_source": "self-taken",
        "model": model_rel, "model_raw": model_rel.replace("model.obj", "model_raw.obj"),
        "model_source": "self-scanned", "3d_keypoints": model_rel.replace("model.obj", "3d_keypoints.txt"),
        "voxel": model_rel.replace("model.obj", "voxel.mat"),
        "rot_mat": pose["rot_mat"], "trans_mat": pose["trans_mat"], "focal_length": pose["focal_length"],
        "cam_position": [float(x) for x in centre_cam], "inplane_rotation": 0.0,
        "truncated": False, "occluded": False, "slightly_occluded": False,
        "bbox": [int(b) for b in bbox],
    }


def _bbox(mask):
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    return [cols[0], rows[0], cols[-1] + 1, rows[-1] + 1]


def make_pix3d_photos(root, bad: bool = True) -> dict:
    """Write the Pix3D tree under ``root``.

    Returns ``{"root", "records", "photos": {key: {"K", "E" (file frame), "size", "scale",
    "offset", "record"}}, "models": {model key: {"scale", "offset", "mesh" (normalised)}},
    "bad": {kind: record index}, "bad_photos": {kind: key}}``.
    """
    from PIL import Image

    from datagen.sources.pix3d import pose_fields

    root = Path(root)
    records, photos, models, bad_idx, bad_photos = [], {}, {}, {}, {}
    counter: dict[str, int] = {}

    def stem_for(cat):
        counter[cat] = counter.get(cat, 0) + 1
        return f"{counter[cat]:04d}"

    def save(cat, stem, rgb, mask, ext="jpg"):
        (root / "img" / cat).mkdir(parents=True, exist_ok=True)
        (root / "mask" / cat).mkdir(parents=True, exist_ok=True)
        Image.fromarray(rgb).save(root / "img" / cat / f"{stem}.{ext}", quality=95)
        Image.fromarray(mask.astype(np.uint8) * 255).save(root / "mask" / cat / f"{stem}.png")

    arrays = {}
    for cat, proc, idx, name, scale, offset in MODELS:
        mesh = _normalised_shape(proc, idx)
        rel = f"model/{cat}/{name}/model.obj"
        write_model(root / "model" / cat / name, mesh, scale, offset)
        models[f"pix3d/{cat}/{name}"] = {"scale": scale, "offset": np.asarray(offset, np.float64), "mesh": mesh}
        arrays[cat] = (file_mesh_arrays(mesh, scale, offset), rel, scale, offset)

    for i, (m, size, ff, direction, dist, aim) in enumerate(PHOTOS):
        cat, _, _, name, scale, offset = MODELS[m]
        (v, f, c), rel, _, _ = arrays[cat]
        K, E = photo_camera(offset, scale, size, ff, direction, dist, aim)
        rgb, mask = _render_photo(v, f, c, K, E, size, seed=i)
        stem = stem_for(cat)
        save(cat, stem, rgb, mask)
        rec = _record(cat, stem, size, rel, pose_fields(E[:3, :3], E[:3, 3], K, size[0]), _bbox(mask), K, E)
        records.append(rec)
        photos[f"pix3d/{cat}/{name}/{stem}"] = {"K": K, "E": E, "size": size, "scale": scale,
                                                "offset": np.asarray(offset, np.float64), "record": rec,
                                                "mask": mask}
    # a truncated, an occluded and a slightly occluded photo: dropped, as the paper does (the last
    # kept with the source's drop_slightly_occluded: false)
    for flag in ("truncated", "occluded", "slightly_occluded"):
        rec = dict(records[0])
        stem = stem_for("chair")
        rec.update(img=f"img/chair/{stem}.jpg", mask=f"mask/chair/{stem}.png", **{flag: True})
        for k in ("img", "mask"):
            (root / rec[k]).write_bytes((root / records[0][k]).read_bytes())
        records.append(rec)
    if bad:
        base = records[0]
        good_files = {"img": base["img"], "mask": base["mask"]}

        def add(kind, **change):
            rec = json.loads(json.dumps(base))
            rec.update(good_files)
            rec.update(change)
            bad_idx[kind] = len(records)
            records.append(rec)

        R = np.asarray(base["rot_mat"])
        add("missing", img="img/chair/9999.jpg")
        add("rotation", rot_mat=(R * 1.1).tolist())
        add("behind", trans_mat=[base["trans_mat"][0], base["trans_mat"][1], -abs(base["trans_mat"][2])])
        add("nan", trans_mat=[float("nan"), 0.0, 3.0])
        add("outside", img="../outside.jpg")
        add("non_utf8", img="img/chair/caf\udce9.jpg")
        add("reflection", rot_mat=(R * np.array([[1.0], [1.0], [-1.0]])).tolist())
        # the non-UTF-8 file exists (so only its name is at fault)
        bdir = os.fsencode(root / "img" / "chair")
        with open(os.path.join(bdir, b"caf\xe9.jpg"), "wb") as fh:
            fh.write((root / base["img"]).read_bytes())
        (root.parent / "outside.jpg").write_bytes((root / base["img"]).read_bytes())
        # faults only the pixels show: an empty mask, a mask of another size
        for kind in BAD_PHOTOS:
            cat, _, _, name, _, _ = MODELS[0]
            stem = stem_for(cat)
            rec = json.loads(json.dumps(base))
            rec.update(img=f"img/{cat}/{stem}.jpg", mask=f"mask/{cat}/{stem}.png")
            rgb = np.asarray(Image.open(root / base["img"]))
            mask = np.zeros(rgb.shape[:2], bool) if kind == "empty_mask" else np.ones((10, 12), bool)
            save(cat, stem, rgb, mask)
            bad_photos[kind] = f"pix3d/{cat}/{name}/{stem}"
            records.append(rec)
    text = json.dumps(records, ensure_ascii=False, allow_nan=True)
    # the record with a non-UTF-8 name holds its raw byte, as a file listing of such a folder would
    (root / "pix3d.json").write_bytes(text.encode("utf-8", "surrogateescape"))
    return {"root": root, "records": records, "photos": photos, "models": models, "bad": bad_idx,
            "bad_photos": bad_photos}


def pix3d_entry(resolution: int = 64, **render) -> dict:
    """A catalogue entry (as :func:`datagen.sources.catalogue_entry` gives) for the fixture."""
    from datagen.sources import catalogue_entry

    entry = catalogue_entry("pix3d")
    entry["render"] = {**entry["render"], "resolution": resolution, "spp": 4, "points": 4000,
                       "shard_size": 4, **render}
    return entry
