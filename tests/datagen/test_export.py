"""``datagen export``: the exported files, read back with other tools (trimesh, OpenEXR,
Pillow, json), equal the shard's arrays."""

import json

import numpy as np
import OpenEXR
import pytest
import trimesh
from PIL import Image

from common.ply import write_ply
from datagen.inspection.export import export
from datagen.inspection.samples import read_sample


@pytest.fixture(scope="module")
def exported(tmp_path_factory, fake_build):
    data = fake_build(n_models=2, views=3, res=24)
    key = "table/m0-1"
    out = tmp_path_factory.mktemp("exp") / "sample"
    files = export(data, key, out)
    _, row, attrs = read_sample(data, key)
    return out, files, row, attrs


def _exr(path) -> dict[str, np.ndarray]:
    with OpenEXR.File(str(path)) as f:
        return {name: np.array(ch.pixels) for name, ch in f.channels().items()}


def test_file_list(exported):
    out, files, row, _ = exported
    v, f = len(row["rgb"]), len(row["view_depth"])
    want = {*(f"view_depth_{i}.exr" for i in range(f)), *(f"coord_{i}.exr" for i in range(v)),
            *(f"rgb_{i}.png" for i in range(v)), *(f"view_texture_{i}.png" for i in range(f)),
            "points.ply", "cameras.json"}
    assert {p.name for p in files} == want == {p.name for p in out.iterdir()}


def test_ply_reads_back_with_trimesh(exported):
    out, _, row, _ = exported
    cloud = trimesh.load(out / "points.ply", process=False)
    assert isinstance(cloud, trimesh.PointCloud)
    pts = row["points"]
    assert len(cloud.vertices) == len(pts) > 0
    assert np.array_equal(cloud.vertices, pts[:, :3].astype(np.float32).astype(np.float64))
    want = np.clip(np.round(pts[:, 3:6] * 255), 0, 255).astype(np.uint8)
    assert np.array_equal(np.asarray(cloud.colors)[:, :3], want)


def test_exr_reads_back_with_openexr(exported):
    out, _, row, _ = exported
    for i, d in enumerate(row["view_depth"]):
        ch = _exr(out / f"view_depth_{i}.exr")
        assert set(ch) == {"Z"} and ch["Z"].dtype == np.float32
        assert np.array_equal(ch["Z"], d.astype(np.float32))
        assert (d > 0).any()
    for i, (c, m) in enumerate(zip(row["coord"], row["coord_mask"])):
        ch = _exr(out / f"coord_{i}.exr")
        assert set(ch) == {"X", "Y", "Z", "A"}
        got = np.stack([ch["X"], ch["Y"], ch["Z"]], -1)
        assert np.array_equal(got, c.astype(np.float32))  # float16 in the shard: exact in float32
        assert np.array_equal(ch["A"], m.astype(np.float32)) and m.any()


def test_png_reads_back_with_pillow(exported):
    out, _, row, _ = exported
    for i, (rgb, m) in enumerate(zip(row["rgb"], row["mask"])):
        with Image.open(out / f"rgb_{i}.png") as im:
            assert im.mode == "RGBA"
            a = np.asarray(im)
        assert np.array_equal(a[..., :3], rgb)
        assert np.array_equal(a[..., 3], np.where(m, 255, 0))
    for i, t in enumerate(row["view_texture"]):
        with Image.open(out / f"view_texture_{i}.png") as im:
            assert im.mode == "RGB"
            assert np.array_equal(np.asarray(im), t)


def test_cameras_json(exported):
    out, _, row, attrs = exported
    cams = json.loads((out / "cameras.json").read_text())
    assert cams["key"] == "table/m0-1" and cams["resolution"] == int(attrs["resolution"])
    assert np.array_equal(np.array(cams["K"]), np.asarray(attrs["K"]))
    assert np.array_equal(np.array(cams["input_world_to_camera"]), row["in_extrinsic"])
    assert np.array_equal(np.array(cams["fixed_world_to_camera"]), attrs["view_extrinsic"])


def test_write_ply_grey_and_empty(tmp_path):
    xyz = np.array([[0.0, 0.25, -0.5], [1.0, 2.0, 3.0]])
    write_ply(tmp_path / "g.ply", xyz)
    cloud = trimesh.load(tmp_path / "g.ply", process=False)
    assert np.array_equal(cloud.vertices, xyz)
    assert (np.asarray(cloud.colors)[:, :3] == 200).all()
    write_ply(tmp_path / "e.ply", np.zeros((0, 6)))
    assert b"element vertex 0\n" in (tmp_path / "e.ply").read_bytes()
    with pytest.raises(ValueError, match="points must be"):
        write_ply(tmp_path / "bad.ply", np.zeros((3, 4)))
