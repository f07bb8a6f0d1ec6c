"""Pix3D photographs as input views: Pix3D's pose conventions, photo preparation, aligned ground truth.

The module fixture writes a Pix3D tree whose photos are ray casts through known
cameras (tests/pix3dfixture.py) and builds it at 64 x 64; the tests check that the
build reads each camera back, that the aligned coordinate image agrees with the
photo's mask and with an Embree ray cast through the recovered camera, that a
wrong axis convention would not, and that bad records are refused one by one.
"""

from __future__ import annotations

import numpy as np
import pytest

from common import camera
from datagen.sources import pix3d, pix3d_photos
from datagen.sources.pix3d_photos import Crop, crop_box, prepare_photo
from tests import pix3dfixture as p3

RES = 64


def _iou(a, b) -> float:
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    return float((a & b).sum() / max((a | b).sum(), 1))


# --------------------------------------------------------------------------- pure functions


def test_pose_fields_round_trip():
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    t = np.array([0.1, -0.2, 3.0])
    K = np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])
    f = pix3d.pose_fields(R, t, K, 640)
    assert f["focal_length"] == pytest.approx(700 * 32 / 640)
    np.testing.assert_allclose(pix3d.photo_intrinsics(f["focal_length"], 640, 480), K)
    E = pix3d.photo_extrinsic(f["rot_mat"], f["trans_mat"])
    np.testing.assert_allclose(E[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(E[:3, 3], t, atol=1e-12)
    # Pix3D's rot_mat/trans_mat act on the file's vertices; its camera sees world -x to the image's right
    v = rng.normal(size=(5, 3))
    w = v @ np.asarray(f["rot_mat"]).T + np.asarray(f["trans_mat"])
    uv, z = camera.project(v, K, E)
    np.testing.assert_allclose(uv[:, 0], K[0, 2] - K[0, 0] * w[:, 0] / w[:, 2])
    np.testing.assert_allclose(uv[:, 1], K[1, 2] - K[1, 1] * w[:, 1] / w[:, 2])
    np.testing.assert_allclose(z, w[:, 2])


def test_object_frame_and_crop_carry_the_camera():
    """A file-frame point, projected into the photo and cropped, lands where the converted camera puts it."""
    rng = np.random.default_rng(1)
    E = camera.look_at((1.0, 2.0, 5.0), (0.3, 0.4, 0.1))
    K = pix3d.photo_intrinsics(40.0, 640, 480)
    centre, diagonal = np.array([0.3, 0.4, 0.1]), 2.5
    En = pix3d.to_object_frame(E, centre, diagonal)
    np.testing.assert_allclose(pix3d.from_object_frame(En, centre, diagonal), E, atol=1e-12)
    crop = Crop(100, -20, 300, 64)
    pts = centre + diagonal * rng.uniform(-0.3, 0.3, size=(50, 3))
    uv, z = camera.project(pts, K, E)
    expect = (uv - [crop.x0, crop.y0]) * crop.scale
    uv2, z2 = camera.project((pts - centre) / diagonal, crop.intrinsics(K), En)
    np.testing.assert_allclose(uv2, expect, atol=1e-9)
    np.testing.assert_allclose(z2, z / diagonal)


def test_prepare_photo_keeps_the_aspect_ratio():
    rgb = np.full((120, 200, 3), 90, np.uint8)
    mask = np.zeros((120, 200), bool)
    mask[30:78, 40:64] = True  # 24 wide, 48 tall, square pixels
    rgb[mask] = (200, 10, 10)
    out, m, crop = prepare_photo(rgb, mask, 32, margin=0.1)
    assert crop == crop_box(mask, 32, 0.1) and crop.side == 58  # ceil(48 * 1.2)
    assert (crop.x0, crop.y0) == (23, 25)  # centred on the box
    _, m0, crop0 = prepare_photo(rgb, mask, 32, margin=0.0)
    rows, cols = np.flatnonzero(m0.any(1)), np.flatnonzero(m0.any(0))
    assert crop0.side == 48 and rows.size == 32 and cols.size == 16  # a 1:2 box stays 1:2
    assert m0.sum() == 32 * 16
    assert (out[~m] == 0).all() and np.median(out[m][:, 0]) == 200  # black background, the object kept
    kept, _, _ = prepare_photo(rgb, mask, 32, margin=0.1, background="keep")
    assert np.median(kept[~m]) == 90 and (kept[~m] > 0).all()  # the photo's own background
    # a box at the image border: padded, not shifted
    edge = np.zeros((120, 200), bool)
    edge[0:20, 0:30] = True
    _, m2, c2 = prepare_photo(rgb, edge, 30, margin=0.0)
    assert (c2.x0, c2.y0, c2.side) == (0, -5, 30) and m2[5:25].all() and not m2[:5].any()
    with pytest.raises(ValueError, match="empty"):
        prepare_photo(rgb, np.zeros_like(mask), 32)


def test_pose_problems_are_named():
    good = {"rot_mat": np.eye(3).tolist(), "trans_mat": [0, 0, 3.0], "focal_length": 35.0}
    assert pix3d.pose_problem(good) is None
    cases = {
        "not orthonormal": {"rot_mat": (np.eye(3) * 1.01).tolist()},
        "reflection": {"rot_mat": np.diag([1.0, 1.0, -1.0]).tolist()},
        "behind the camera": {"trans_mat": [0, 0, -1.0]},
        "non-finite": {"focal_length": float("inf")},
        "3 x 3": {"rot_mat": [[1, 0], [0, 1]]},
        "3 numbers": {"trans_mat": "0 0 3"},
        "img_size": {"img_size": [640]},
    }
    for words, change in cases.items():
        assert words in pix3d.pose_problem({**good, **change})


# --------------------------------------------------------------------------- the fixture's build


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    import h5py

    from datagen.build import build
    from datagen.settings import BuildOptions
    from datagen.shards import decode_strings

    base = tmp_path_factory.mktemp("pix3d")
    info = p3.make_pix3d_photos(base / "root")
    man = build("pix3d", base / "out", BuildOptions(source_root=base / "root", entry=p3.pix3d_entry(RES), quiet=True))
    rows = {}
    for s in man["shards"]:
        with h5py.File(base / "out" / s["file"], "r") as f:
            keys = decode_strings(f["key"][()])
            for i, k in enumerate(keys):
                rows[k] = {name: f[name][i] for name in f if name not in ("key", "category", "split", "degraded")}
    return {"info": info, "manifest": man, "rows": rows, "out": base / "out"}


def test_build_keeps_the_good_photos_and_names_the_bad_ones(built):
    man, info = built["manifest"], built["info"]
    assert sorted(built["rows"]) == sorted(info["photos"])
    reasons = [s["reason"] for s in man["skipped"]]
    assert len(reasons) == len(p3.BAD_RECORDS)
    for kind, words in p3.BAD_RECORDS.items():
        rec = [s for s in man["skipped"] if s["record"].split(" record ")[1].split(" ")[0] == str(info["bad"][kind])]
        assert len(rec) == 1 and words in rec[0]["reason"], (kind, rec)
    assert all("\n" not in r for r in reasons)
    failures = {f["key"]: f["reason"] for f in man["failures"]}
    assert set(failures) == set(info["bad_photos"].values())
    for kind, key in info["bad_photos"].items():
        assert p3.BAD_PHOTOS[kind] in failures[key] and "\n" not in failures[key]
    assert man["config"]["photo"] == {"margin": pix3d_photos.DEFAULT_MARGIN, "background": "black"}


def test_slightly_occluded_photos_are_dropped_as_the_paper_and_counted(built):
    """The paper drops slightly occluded photos too (4476 seen, 1048 unseen kept); the manifest gives
    the images kept per category beside those totals; the source's drop_slightly_occluded: false
    keeps them."""
    from datagen.sources import catalogue_entry, resolve_source

    man, info = built["manifest"], built["info"]
    slight = [r for r in info["records"] if r.get("slightly_occluded")]
    assert len(slight) == 1
    assert man["source"]["drop_slightly_occluded"] is True
    kept = {}
    for k in info["photos"]:
        kept[k.split("/")[1]] = kept.get(k.split("/")[1], 0) + 1
    for k in info["bad_photos"].values():  # listed and planned, then failed in the build
        kept[k.split("/")[1]] += 1
    images = man["pix3d_images"]
    assert images["paper"] == {"seen": 4476, "unseen": 1048}
    assert {**images["seen"], **images["unseen"]} == kept and set(images["unseen"]) == {"bed"}
    entry = catalogue_entry("pix3d")
    strict = resolve_source(entry, info["root"])
    loose = resolve_source({**entry, "source": {**entry["source"], "drop_slightly_occluded": False}}, info["root"])
    extra = [r for r in loose if r.key not in {s.key for s in strict}]
    assert len(loose) == len(strict) + 1 and len(extra) == 1 and extra[0].get("slightly_occluded")


def test_build_recovers_each_photos_camera(built):
    """Points projected by the known camera into the photo, then cropped, land where the shard's
    (in_intrinsic, in_extrinsic) put their normalised twins."""
    rng = np.random.default_rng(2)
    for key, ph in built["info"]["photos"].items():
        row = built["rows"][key]
        x0, y0, side = row["photo_box"]
        assert tuple(row["photo_size"]) == ph["size"]
        scale, offset = ph["scale"], ph["offset"]
        pts_n = rng.uniform(-0.4, 0.4, size=(100, 3))
        uv, z = camera.project(pts_n * scale + offset, ph["K"], ph["E"])
        expect = (uv - [x0, y0]) * (RES / side)
        got, z2 = camera.project(pts_n, row["in_intrinsic"][0].astype(np.float64),
                                 row["in_extrinsic"][0].astype(np.float64))
        np.testing.assert_allclose(got, expect, atol=2e-3)
        np.testing.assert_allclose(z2, z / scale, rtol=1e-5)


def _embree(mesh, K, E, res=RES):
    from datagen.groundtruth.fidelity import _trimesh_of

    tm = _trimesh_of(mesh)
    return p3.ray_cast(tm.vertices, tm.faces, K, E, res, res)[0]


def test_aligned_coordinates_agree_with_the_photo_and_the_ray_cast(built):
    from datagen.groundtruth.fidelity import _trimesh_of, reference

    for key, row in built["rows"].items():
        mesh = built["info"]["models"][key.rsplit("/", 1)[0]]["mesh"]
        cm, photo_mask = row["coord_mask"][0], row["mask"][0]
        iou_photo = _iou(cm, photo_mask)
        assert iou_photo >= 0.97, (key, iou_photo)
        assert row["photo_mask_iou"] == pytest.approx(iou_photo, abs=1e-6)
        K, E = row["in_intrinsic"][0].astype(np.float64), row["in_extrinsic"][0].astype(np.float64)
        depth, hit, pos = reference(_trimesh_of(mesh), K, E[None], RES)
        assert _iou(cm, hit[0]) >= 0.98, key
        both = cm & hit[0]
        err = np.linalg.norm(row["coord"][0].astype(np.float64) - pos[0], axis=-1)[both]
        assert err.mean() <= 0.0045 and np.median(err) < 1e-3, (key, err.mean())
        # the depth behind coord is the camera z of the hit (the design's target: <= 2% off by > 0.02)
        z = (row["coord"][0].astype(np.float64) @ E[2, :3] + E[2, 3])[both]
        assert (np.abs(z - depth[0][both]) > 0.02).mean() <= 0.02
        assert np.median(np.abs(z - depth[0][both])) < 1e-3


#: Ways to read Pix3D's fields, right and wrong: rot_mat R, trans_mat t -> file-frame OpenCV E.
CONVENTIONS = {
    "demo": lambda R, t: pix3d.photo_extrinsic(R, t),
    "with the OBJ import's axis change": lambda R, t: pix3d.photo_extrinsic(
        np.asarray(R) @ pix3d.BLENDER_OBJ_IMPORT_AXES, t),
    "Blender camera taken as OpenCV": lambda R, t: np.block([[np.asarray(R), np.asarray(t)[:, None]],
                                                              [np.zeros((1, 3)), np.ones((1, 1))]]),
    "rot_mat transposed": lambda R, t: pix3d.photo_extrinsic(np.asarray(R).T, t),
}


@pytest.mark.parametrize("convention", list(CONVENTIONS))
def test_only_the_demos_convention_aligns_the_model(built, convention):
    """The model's silhouette through the camera each convention reads from pix3d.json, against
    the photo's mask: IoU >= 0.97 for Pix3D's own (its rendering demo's), far lower for the others."""
    worst = 1.0
    for key, ph in built["info"]["photos"].items():
        row = built["rows"][key]
        rec = ph["record"]
        mesh, centre, diagonal = pix3d_photos.load_model(built["info"]["root"] / rec["model"])
        E = pix3d.to_object_frame(CONVENTIONS[convention](rec["rot_mat"], rec["trans_mat"]), centre, diagonal)
        K = pix3d.photo_intrinsics(rec["focal_length"], *ph["size"])
        x0, y0, side = row["photo_box"]
        K = Crop(int(x0), int(y0), int(side), RES).intrinsics(K)
        worst = min(worst, _iou(_embree(mesh, K, E), row["mask"][0]))
    if convention == "demo":
        assert worst >= 0.97
    else:
        assert worst < 0.6, worst


def test_rgb_is_the_prepared_photo(built):
    from PIL import Image

    for key, ph in built["info"]["photos"].items():
        row = built["rows"][key]
        rgb = np.asarray(Image.open(built["info"]["root"] / ph["record"]["img"]).convert("RGB"))
        m = np.asarray(Image.open(built["info"]["root"] / ph["record"]["mask"]).convert("L")) > 127
        out, mask, crop = prepare_photo(rgb, m, RES)
        np.testing.assert_array_equal(row["rgb"][0], out)
        np.testing.assert_array_equal(row["mask"][0], mask)
        assert (row["rgb"][0][~mask] == 0).all()
        assert row["view_depth"].shape == (8, RES, RES) and (row["view_depth"] > 0).any(axis=(1, 2)).all()
        assert row["points"].shape[1] == 6 and row["points_1024"].shape == (1024, 6)


def test_inspect_shows_photo_mask_and_aligned_coordinates(built, tmp_path):
    from PIL import Image

    from datagen.inspection.samples import inspect
    from common.pictures import colorize_coord

    key = sorted(built["rows"])[0]
    png = tmp_path / "sample.png"
    text = inspect(built["out"], key=key, png=str(png))
    assert "photo, mask and aligned object coordinates side by side" in text
    assert f"{len(p3.BAD_RECORDS)} source records skipped" in text and "not orthonormal" in text
    assert "IoU of the aligned coordinates' mask with the photo's mask" in text
    img = np.asarray(Image.open(png).convert("RGB"))
    row = built["rows"][key]
    tile, pad, label = 128, 2, 110  # datagen.preview.grid's layout
    tiles = [img[pad:pad + tile, label + pad + c * (tile + pad):label + pad + c * (tile + pad) + tile]
             for c in range(3)]
    up = lambda a: np.asarray(Image.fromarray(a).resize((tile, tile), Image.NEAREST))  # noqa: E731
    np.testing.assert_array_equal(tiles[0], up(row["rgb"][0]))
    np.testing.assert_array_equal(tiles[1][..., 0] == 0, up(row["mask"][0].astype(np.uint8)) > 0)
    np.testing.assert_array_equal(tiles[2], up(colorize_coord(row["coord"][0], row["coord_mask"][0])))
