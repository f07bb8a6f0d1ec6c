"""recon.inference.image_to_cloud and ``recon predict``: one image file to a PLY and a figure, and its input errors.

The runs here are untrained nets written with recon.train.checkpoint (random weights,
``resolution`` in their meta); training through recon.train is covered in
test_evaluate.py. The input image is a render of the ``smoke`` build.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from PIL import Image  # noqa: E402

from recon.train import checkpoint as ck  # noqa: E402
from recon.inference import image_to_cloud as pr  # noqa: E402
from recon.commands import predict as predict_command  # noqa: E402
from recon.data.datasets import ModelRows  # noqa: E402
from recon.inference.reconstructor import Reconstructor  # noqa: E402
from recon.nets import build_net  # noqa: E402

TINY_NET = dict(n_down=3, base=4, max_channels=16, dropout_inner=1)


def read_ply(path):
    """(header lines, structured array) of a binary little-endian PLY with x y z red green blue."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode("ascii").splitlines()
    assert header[0] == "ply" and header[1] == "format binary_little_endian 1.0"
    n = int(next(h for h in header if h.startswith("element vertex")).split()[-1])
    props = [h.split()[1:] for h in header if h.startswith("property")]
    assert props == [["float", "x"], ["float", "y"], ["float", "z"],
                     ["uchar", "red"], ["uchar", "green"], ["uchar", "blue"]]
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    assert len(raw) - end == n * dt.itemsize
    return header, np.frombuffer(raw[end:], dtype=dt)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    from datagen.build import build
    from datagen.settings import BuildOptions

    folder = tmp_path_factory.mktemp("smoke")
    build("smoke", folder, BuildOptions(quiet=True))
    return folder


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("runs")
    out = []
    for kind in ("coord", "mdcn", "mtdcn"):
        torch.manual_seed(0)
        spec = dict(TINY_NET) if kind == "coord" else dict(TINY_NET, views=8)
        net = build_net(kind, **spec)
        ck.save_checkpoint(folder / kind / "model.ckpt", ck.state_dict_to_tensors(net.state_dict(), "model."),
                           {"kind": kind, "net": spec, "resolution": [32, 32]})
        out.append(str(folder / kind))
    return out


@pytest.fixture(scope="module")
def sample(smoke, tmp_path_factory):
    """An RGBA render (alpha = silhouette) of a test model, its RGB twin and the row."""
    folder = tmp_path_factory.mktemp("images")
    row = ModelRows(smoke, "test")[0]
    rgb, mask = row["rgb"][0], row["mask"][0]
    Image.fromarray(np.dstack([rgb, mask.astype(np.uint8) * 255])).save(folder / "in.png")
    Image.fromarray(rgb).save(folder / "rgb.png")
    Image.fromarray(mask.astype(np.uint8) * 255).save(folder / "mask.png")
    return {"folder": folder, "rgb": rgb, "mask": mask}


def test_predict_writes_ply_and_png(runs, sample, tmp_path, capsys):
    out = tmp_path / "out" / "cloud.ply"
    assert predict_command.main([str(sample["folder"] / "in.png"), "--runs", *runs, "--out", str(out)]) == 0
    assert "S_d+t" in capsys.readouterr().out
    res = pr.predict(sample["folder"] / "in.png", runs, tmp_path / "again.ply")
    header, rec = read_ply(out)
    assert len(rec) == res["n_points"] > 0
    cloud = res["cloud"]
    np.testing.assert_array_equal(np.stack([rec["x"], rec["y"], rec["z"]], 1), cloud[:, :3])
    np.testing.assert_array_equal(np.stack([rec["red"], rec["green"], rec["blue"]], 1),
                                  np.round(cloud[:, 3:] * 255).astype(np.uint8))
    np.testing.assert_array_equal(res["result"]["mask"], sample["mask"])  # mask from the alpha channel
    png = Image.open(out.with_suffix(".png"))
    png.load()
    assert png.size[0] > 256 and png.size[1] > 256


def test_predict_mask_sources(runs, sample, tmp_path):
    rec = Reconstructor.from_runs(runs)
    rgb, m = pr.prepare(sample["folder"] / "rgb.png", rec, mask=sample["folder"] / "mask.png")
    np.testing.assert_array_equal(m, sample["mask"])
    assert (rgb[~m] == 0).all() and (rgb[m] == sample["rgb"][m]).all()
    # the black render background: the plain-background rule finds the object
    _, auto = pr.prepare(sample["folder"] / "rgb.png", rec, background="black")
    iou = (auto & sample["mask"]).sum() / (auto | sample["mask"]).sum()
    assert iou > 0.8
    res = pr.predict(sample["folder"] / "rgb.png", None, tmp_path / "p.ply", pr.PredictOptions(method="P_d"),
                     reconstructor=rec)
    assert res["method"] == "P_d" and res["n_points"] == auto.sum()


def test_background_mask_known_answer():
    img = np.full((20, 20, 3), 250, np.uint8)                  # near-white background
    yy, xx = np.mgrid[:20, :20]
    disc = (yy - 10) ** 2 + (xx - 10) ** 2 <= 36
    img[disc] = (200, 30, 30)
    hole = (yy - 10) ** 2 + (xx - 10) ** 2 <= 4
    img[hole] = 255                                             # background-coloured, but inside the object
    m = pr.background_mask(img, "auto", tolerance=10)
    np.testing.assert_array_equal(m, disc)
    np.testing.assert_array_equal(pr.background_mask(img, "white", tolerance=10), disc)
    assert pr.background_mask(img, "black", tolerance=10).all()  # nothing is black: all object
    with pytest.raises(ValueError, match="background must be"):
        pr.background_mask(img, "green")


def test_predict_errors(runs, sample, tmp_path, capsys):
    out = str(tmp_path / "c.ply")
    big = tmp_path / "big.png"
    Image.fromarray(np.zeros((64, 48, 3), np.uint8) + 80).save(big)
    assert predict_command.main([str(big), "--runs", *runs, "--out", out]) == 2
    err = capsys.readouterr().err
    assert "48x64" in err and "expect 32x32" in err and "--resize" in err and "Traceback" not in err
    # resized: a 64 x 64 upscale of the input works
    up = tmp_path / "up.png"
    Image.fromarray(np.dstack([sample["rgb"], sample["mask"].astype(np.uint8) * 255])).resize(
        (64, 64), Image.NEAREST).save(up)
    assert predict_command.main([str(up), "--runs", *runs, "--out", out, "--resize"]) == 0
    capsys.readouterr()

    text = tmp_path / "notes.png"
    text.write_text("not an image")
    assert predict_command.main([str(text), "--runs", *runs, "--out", out]) == 2
    err = capsys.readouterr().err
    assert str(text) in err and "not a decodable image" in err

    blank = tmp_path / "blank.png"
    Image.fromarray(np.zeros((32, 32), np.uint8)).save(blank)
    assert predict_command.main([str(sample["folder"] / "rgb.png"), "--mask", str(blank), "--runs", *runs, "--out", out]) == 2
    assert "mask is empty" in capsys.readouterr().err
    plain = tmp_path / "plain.png"
    Image.fromarray(np.full((32, 32, 3), 255, np.uint8)).save(plain)
    assert predict_command.main([str(plain), "--runs", *runs, "--out", out]) == 2
    assert "mask is empty" in capsys.readouterr().err

    missing = tmp_path / "no-run"
    assert predict_command.main([str(sample["folder"] / "in.png"), "--runs", str(missing), "--out", out]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "no such run folder" in err
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    assert predict_command.main([str(sample["folder"] / "in.png"), "--runs", str(unfinished), "--out", out]) == 2
    assert "no model.ckpt" in capsys.readouterr().err
    assert predict_command.main([str(tmp_path / "nothing.png"), "--runs", *runs, "--out", out]) == 2
    assert "nothing.png: no such image" in capsys.readouterr().err
    assert predict_command.main([str(sample["folder"] / "in.png"), "--runs", runs[1], "--out", out]) == 2
    assert "coord" in capsys.readouterr().err
