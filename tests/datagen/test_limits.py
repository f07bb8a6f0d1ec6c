"""Resource caps (common/limits.py) on every decode path: images, OBJ/GLB/PLY textures, file size, instancing."""

from __future__ import annotations


import numpy as np
import pytest
from PIL import Image

from common import limits
from common.errors import InputError
from datagen.mesh import MeshError, load_mesh
from tests import meshfixtures as mf


def _big_png(path, n: int = 12000):
    Image.new("L", (n, n)).save(path)  # 144 Mpx, about 140 kB: over PIL's own bomb threshold
    return path


def test_open_image_refuses_over_the_cap_without_a_bomb_error(tmp_path):
    png = _big_png(tmp_path / "big.png")
    with pytest.raises(InputError, match=r"big\.png: input image is too large \(12000 x 12000.*DENSEPC_MAX_IMAGE_PIXELS"):
        limits.open_image(png, "input image")


def test_open_image_follows_a_raised_cap(tmp_path, monkeypatch):
    png = _big_png(tmp_path / "big.png")
    monkeypatch.setenv(limits.IMAGE_PIXELS.env, str(200_000_000))
    im = limits.open_image(png)
    assert im.size == (12000, 12000)


def test_open_image_names_undecodable_and_missing_files(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(InputError, match=r"bad\.png: not a decodable image"):
        limits.open_image(bad)
    with pytest.raises(InputError, match=r"none\.png: no such image"):
        limits.open_image(tmp_path / "none.png")


def test_a_bad_cap_value_is_named(monkeypatch):
    monkeypatch.setenv(limits.FACES.env, "lots")
    with pytest.raises(InputError, match=limits.FACES.env):
        limits.max_faces()


@pytest.mark.parametrize("writer", ["obj", "glb", "ply"])
def test_texture_pixel_cap_on_every_format(tmp_path, monkeypatch, writer):
    if writer == "obj":
        path = mf.write_textured_obj(tmp_path, texture_size=64)
    elif writer == "glb":
        path = mf.write_textured_glb(tmp_path, texture_size=64)
    else:
        mf.write_png(tmp_path / "tex.png", mf.quadrant_texture(64))
        head = ["ply", "format ascii 1.0", "comment TextureFile tex.png", "element vertex 3", "property float x",
                "property float y", "property float z", "property float s", "property float t", "element face 1",
                "property list uchar int vertex_indices", "end_header"]
        path = tmp_path / "t.ply"
        path.write_text("\n".join(head + ["0 0 0 0 0", "1 0 0 1 0", "0 1 0 0 1", "3 0 1 2"]) + "\n")
    assert [p.texture.shape[:2] for p in load_mesh(path).parts if p.texture is not None] == [(64, 64)]
    monkeypatch.setenv(limits.IMAGE_PIXELS.env, "1000")
    with pytest.raises(MeshError, match=r"too large \(64 x 64 = 4,096 pixels\)"):
        load_mesh(path)


def test_mesh_file_size_cap(tmp_path, monkeypatch):
    path = mf.write_box_obj(tmp_path)
    monkeypatch.setenv(limits.MESH_BYTES.env, "100")
    with pytest.raises(MeshError, match=r"too large .*DENSEPC_MAX_MESH_BYTES"):
        load_mesh(path)


def test_glb_instances_are_counted_before_they_are_expanded(tmp_path):
    import trimesh

    box = trimesh.creation.box()  # 12 triangles
    scene = trimesh.Scene()
    for i in range(50):
        T = np.eye(4)
        T[0, 3] = 2.0 * i
        scene.add_geometry(box, geom_name="box", node_name=f"n{i}", transform=T)
    path = tmp_path / "many.glb"
    path.write_bytes(scene.export(file_type="glb"))
    assert load_mesh(path).n_faces == 600
    with pytest.raises(MeshError, match=r"600 triangles after expanding instances.*max_faces=599"):
        load_mesh(path, max_faces=599)
