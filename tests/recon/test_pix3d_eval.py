"""recon evaluate and recon predict on Pix3D photographs (the fixture of tests/pix3dfixture.py).

The Pix3D fixture is built at the smoke nets' resolution (32 x 32) with 40,000
stored ground-truth points; the nets are the tiny runs of tests/recon/test_evaluate.py.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytest.importorskip("torch")

from recon.evaluation import scoring as ev  # noqa: E402
from recon.inference import image_to_cloud as pr  # noqa: E402
from recon.commands import predict as predict_command  # noqa: E402
from tests import pix3dfixture as p3  # noqa: E402
from tests.recon.test_evaluate import build_smoke, train_tiny_runs  # noqa: E402

RES = 32


@pytest.fixture(scope="module")
def pix3d_build(tmp_path_factory):
    from datagen.build import build
    from datagen.settings import BuildOptions

    base = tmp_path_factory.mktemp("pix3d")
    info = p3.make_pix3d_photos(base / "root", bad=False)
    build("pix3d", base / "out", BuildOptions(source_root=base / "root", entry=p3.pix3d_entry(RES, points=40000), quiet=True))
    return {"info": info, "data": base / "out"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    smoke = build_smoke(tmp_path_factory.mktemp("smoke"))
    return train_tiny_runs(smoke, tmp_path_factory.mktemp("runs"))


def test_evaluate_gives_table3_on_the_photos(pix3d_build, runs, tmp_path):
    out = tmp_path / "eval"
    rep = ev.evaluate(pix3d_build["data"], [runs[k] for k in ("coord", "mdcn", "mtdcn")], out,
                      ev.EvaluateOptions(icp=True, icp_iterations=20, progress=False))
    assert rep["n_models"] == len(p3.PHOTOS)
    assert rep["gt_points"] == {"points_1024": 1024, "points": 40000}
    for g in ("points_1024", "points"):
        grp = rep["groups_by_gt"][g]
        assert set(grp["seen"]["categories"]) == {"chair", "sofa"} and set(grp["unseen"]["categories"]) == {"bed"}
        for g2 in ("seen", "unseen"):
            for m in rep["methods"]:
                fig = grp[g2]["mean"][m]
                if fig["n_empty"] == fig["n"]:  # (the 2-step nets' S_dt can be empty after the filters)
                    assert fig["cd"] is None
                    continue
                assert np.isfinite(fig["cd"]) and np.isfinite(fig["cd_icp"]), (g, g2, m)
    # the two protocols differ (other ground-truth samples), the stored 40,000 are the default groups
    a = rep["groups_by_gt"]["points_1024"]["seen"]["mean"]["S_d+t"]["cd"]
    b = rep["groups_by_gt"]["points"]["seen"]["mean"]["S_d+t"]["cd"]
    assert a != b and rep["groups"]["seen"]["mean"]["S_d+t"]["cd"] == b
    ce = rep["coord_error"]
    assert set(ce) == {"seen", "unseen"}
    assert all(np.isfinite(f["coord_error"]) and f["pixels"] > 0 for f in ce["seen"]["categories"].values())
    t = rep["timing"]
    assert t["seconds_per_model"] > 0 and t["models"] == len(p3.PHOTOS)
    print(f"\nPix3D fixture evaluation: {t['seconds_per_model']:.3f} s per photo "
          f"(nets {t['reconstruct_seconds_per_model']:.3f} s, metrics {t['metrics_seconds_per_model']:.3f} s)")

    md = (out / "metrics.md").read_text()
    assert "## Table 3 layout" in md and "## 2D-3D net: coordinate error" in md
    table = md.split("## Table 3 layout")[1].split("\n## ")[0]
    rows = [line.split("|")[1].strip() for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    # the paper's means over images in bold, the means over categories beside them
    assert rows == ["category", "chair", "sofa", "**mean-seen over images**", "mean-seen over categories",
                    "bed", "**mean-unseen over images**", "mean-unseen over categories"]
    assert rep["groups"]["seen"]["mean_kind"] == rep["groups"]["unseen"]["mean_kind"] == "images"
    assert "S_d+t CD (1,024)" in table and "S_d+t ICP (40,000)" in table
    with open(out / "metrics.csv", newline="") as f:
        recs = list(csv.DictReader(f))
    assert {r["gt_points"] for r in recs} == {"1024", "40000"}
    assert all(r["coord_error"] != "" for r in recs)
    js = json.loads((out / "metrics.json").read_text())
    assert "groups_by_gt" in js and "coord_error" in js
    assert js["settings"]["icp_reference"] == "dense"
    # ICP as the authors run it: one alignment onto the dense set, scored against both; 'scored'
    # aligns onto each set: the same figures against the 40,000 points, others against the 1,024
    alt = ev.evaluate(pix3d_build["data"], [runs[k] for k in ("coord", "mdcn", "mtdcn")], None,
                      ev.EvaluateOptions(icp=True, icp_iterations=20, progress=False, icp_reference="scored"))
    for g, same in (("points", True), ("points_1024", False)):
        x = rep["groups_by_gt"][g]["seen"]["mean"]["S_d+t"]
        y = alt["groups_by_gt"][g]["seen"]["mean"]["S_d+t"]
        assert x["cd"] == y["cd"] and (x["cd_icp"] == y["cd_icp"]) == same, g


def test_predict_with_mask_prepares_a_photo_as_the_build(pix3d_build, runs, tmp_path):
    """A 640 x 480 photo with --mask is cropped, padded and resized (aspect kept), as the build does."""
    from PIL import Image

    from datagen.sources.pix3d_photos import prepare_photo

    info = pix3d_build["info"]
    key, ph = next(iter(info["photos"].items()))
    root = info["root"]
    img, mask = root / ph["record"]["img"], root / ph["record"]["mask"]
    assert Image.open(img).size == (640, 480)
    out = tmp_path / "cloud.ply"
    res = pr.predict(img, [runs["coord"]], out, pr.PredictOptions(mask=mask))
    rgb = np.asarray(Image.open(img).convert("RGB"))
    m = np.asarray(Image.open(mask).convert("L")) > 0
    want_rgb, want_mask, _ = prepare_photo(rgb, m, RES)
    np.testing.assert_array_equal(res["result"]["mask"], want_mask)
    assert out.is_file() and res["n_points"] > 0
    # without --mask or --resize a photo of another size is refused, naming both ways out
    assert predict_command.main([str(img), "--runs", str(runs["coord"]), "--out", str(tmp_path / "x.ply")]) == 2
