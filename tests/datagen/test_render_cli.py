"""``python -m datagen render`` of real-world layouts: ShapeNetCore roots, --root, missing materials (issue 13)."""

from __future__ import annotations

import shutil

import pytest

from datagen import shards
from datagen.__main__ import main
from tests import meshfixtures as mf
from tests import sourcefixtures as fx

TINY = ["--views", "1", "--res", "24", "--spp", "2", "--points", "300"]


def _render(capsys, *args):
    rc = main(["render", *map(str, args), *TINY])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _row(folder):
    m = shards.read_manifest(folder)
    with shards.open_shard(folder / m["shards"][0]["file"]) as f:
        row = {k: shards.decode_strings(f[k][()])[0] for k in ("key", "category", "degraded")}
    return m, row


@pytest.mark.parametrize("make", [fx.make_shapenet_v2, fx.make_shapenet_v1])
def test_render_shapenet_model_file(tmp_path, capsys, make):
    info = make(tmp_path / "sn", with_taxonomy=False)
    key = next(k for k in info["keys"] if k.startswith("03001627/"))
    model_dir = tmp_path / "sn" / key
    mesh = model_dir / "models" / "model_normalized.obj" if make is fx.make_shapenet_v2 else model_dir / "model.obj"
    rc, out, err = _render(capsys, mesh, "--out", tmp_path / "out", "--strict-materials")
    assert rc == 0, err  # v2's ../images/texture0.jpg is inside the model's root
    m, row = _row(tmp_path / "out")
    assert row == {"key": key, "category": "chair", "degraded": ""}
    assert m["source"]["root"] == str(model_dir) and m["categories"] == {"seen": ["chair"]}
    assert m["degraded"] == []


def test_render_root_option(tmp_path, capsys):
    # a v2-like layout outside a synset folder: the textures are found only with --root
    obj = mf.write_textured_obj(tmp_path / "mine" / "thing", shapenet_layout=True)
    rc, _, err = _render(capsys, obj, "--out", tmp_path / "a")
    assert rc == 2 and "outside the model folder" in err and err.count("\n") == 1
    rc, _, err = _render(capsys, obj, "--out", tmp_path / "b", "--root", tmp_path / "mine" / "thing")
    assert rc == 0, err
    _, row = _row(tmp_path / "b")
    assert row["key"] == "models/model.obj" and row["degraded"] == ""
    rc, _, err = _render(capsys, obj, "--out", tmp_path / "c", "--root", tmp_path / "elsewhere")
    assert rc == 2 and "not a folder" in err


def test_render_missing_material_degraded_or_strict(tmp_path, capsys):
    corpus = mf.write_missing_material_corpus(tmp_path / "m")
    path, want = next((p, w) for p, w in corpus.items() if "missing_texture/" in p)
    rc, out, err = _render(capsys, path, "--out", tmp_path / "out")
    assert rc == 0, err
    m, row = _row(tmp_path / "out")
    assert want["missing"] in row["degraded"]
    assert [d["reason"] for d in m["degraded"]] == [row["degraded"]]
    assert "degraded" in out
    rc, _, err = _render(capsys, path, "--out", tmp_path / "strict", "--strict-materials")
    assert rc == 2 and want["missing"] in err and path in err and err.count("\n") == 1
    assert not (tmp_path / "strict").exists() or not any((tmp_path / "strict").iterdir())
    shutil.rmtree(tmp_path / "m")
