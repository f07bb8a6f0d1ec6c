"""recon.inference.reconstructor and recon.evaluation on real small builds (procedural shapes, Mitsuba renders).

Fixtures build the ``smoke`` dataset (8 models at 32 x 32, a few seconds) and
tiny runs trained for 2 steps (coord, then a stage-2 folder, then mdcn and
mtdcn), once per module.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from common import camera  # noqa: E402
from common import projection  # noqa: E402
from recon.data import encoding  # noqa: E402
from recon.evaluation import scoring as ev  # noqa: E402
from recon.evaluation.report import aggregate, metric_names  # noqa: E402
from recon.ops import fusion, metrics  # noqa: E402
from recon.commands import evaluate as evaluate_command  # noqa: E402
from recon.data.datasets import ModelRows  # noqa: E402
from recon.inference.reconstructor import InputError, Reconstructor, fusion_for_resolution, oracle, render_cloud  # noqa: E402

TINY_NET = dict(n_down=3, base=4, max_channels=16, dropout_inner=1)


def build_smoke(folder):
    from datagen.build import build
    from datagen.settings import BuildOptions

    build("smoke", folder, BuildOptions(quiet=True))
    return folder


def train_tiny_runs(data, folder) -> dict:
    """coord, mdcn and mtdcn runs trained for 2 steps each on ``data`` (a model build)."""
    from recon.data.stage2_build import Stage2Options, make_stage2
    from recon.train.config import TrainConfig
    from recon.train.loop import train

    cfg = TrainConfig(net_size=dict(TINY_NET), max_steps=2, evaluate=False, quiet=True, device="cpu")
    runs = {"coord": folder / "coord"}
    train("coord", data, runs["coord"], cfg)
    make_stage2(data, runs["coord"], runs["coord"], folder / "stage2", Stage2Options(measure_good_on_train=False))
    for kind in ("mdcn", "mtdcn"):
        runs[kind] = folder / kind
        train(kind, folder / "stage2", runs[kind], cfg)
    return runs


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    return build_smoke(tmp_path_factory.mktemp("smoke"))


@pytest.fixture(scope="module")
def runs(smoke, tmp_path_factory):
    return train_tiny_runs(smoke, tmp_path_factory.mktemp("runs"))


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ----------------------------------------------------------------------------
# infer


def test_fusion_for_resolution_scales_sizes():
    cfg = fusion.FusionConfig()
    assert fusion_for_resolution(cfg, 256) == cfg
    c = fusion_for_resolution(cfg, 64)
    assert c.radius_radius == pytest.approx(cfg.radius_radius * 4)
    assert c.vote_depth_tolerance == pytest.approx(cfg.vote_depth_tolerance * 4)
    assert c.vote_fallback_min_points == round(cfg.vote_fallback_min_points / 16)
    assert c.radius_min_points == round(cfg.radius_min_points / 16)
    assert (c.vote, c.box, c.radius, c.vote_threshold) == (cfg.vote, cfg.box, cfg.radius, cfg.vote_threshold)


def test_render_cloud_known_pixels():
    E = camera.look_at((0.0, 0.0, 2.0))
    res = 33
    pts = np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0],      # centre, red, nearer (z = 2)
                    [0.0, 0.0, -0.3, 0.0, 0.0, 1.0]])     # behind it on the same ray, blue
    img = render_cloud(pts, E, res=res, splat=0, shade=False)
    uv, _ = camera.project(pts[:1, :3], camera.intrinsics(res), E)
    u, v = np.floor(np.reshape(uv, (-1, 2))[0]).astype(int)
    assert (u, v) == (16, 16)
    assert tuple(img[v, u]) == (255, 0, 0)  # the z-test keeps the nearer point
    assert (img.reshape(-1, 3) != 255).any(axis=1).sum() == 1  # one pixel, the rest background
    big = render_cloud(pts, E, res=res, splat=1, shade=False)
    drawn = (big != 255).any(axis=-1)
    assert drawn.sum() == 9 and drawn[v - 1:v + 2, u - 1:u + 2].all()
    assert render_cloud(np.zeros((0, 6)), E, res=8).min() == 255
    with pytest.raises(ValueError, match="points must be"):
        render_cloud(np.zeros((3, 4)), E)


def test_reconstructor_pipeline_matches_references(smoke, runs):
    rows = ModelRows(smoke, "test")
    rec = Reconstructor.from_runs([runs["mtdcn"], runs["coord"], runs["mdcn"]], K=rows.K,
                                  extrinsics=rows.view_extrinsic)
    assert rec.resolution == (32, 32)  # from the run's data folder
    assert rec.methods == ["S_dt", "S_d+t", "S_d", "P_d"]
    items = [rows[i] for i in range(2)]
    rgb = np.stack([it["rgb"][0] for it in items])
    mask = np.stack([it["mask"][0] for it in items])
    res = rec.reconstruct_batch(rgb, mask)
    one = rec.reconstruct(rgb[1], mask[1])
    for k in ("coord", "part_depth", "mdcn_depth", "mtdcn_texture", "S_dt", "S_d+t"):
        np.testing.assert_allclose(one[k], res[1][k], atol=1e-5)  # batching does not change results
    r = res[0]
    H, W = mask.shape[1:]
    # the 2D-3D net, by hand
    with torch.no_grad():
        x = encoding.encode_rgb(torch.from_numpy(rgb[:1]).permute(0, 3, 1, 2))
        coord = rec.nets["coord"](x)[0].permute(1, 2, 0).numpy()
    np.testing.assert_allclose(r["coord"][mask[0]], coord[mask[0]], atol=1e-6)
    assert (r["coord"][~mask[0]] == 0).all()
    assert r["P_d"].shape == (mask[0].sum(), 6)
    # partial views: the numpy pseudo-renderer of datagen at U = 5
    d_ref, idx = projection.project_points(r["P_d"][:, :3], rows.K, rows.view_extrinsic, H, W, U=5)
    np.testing.assert_array_equal(r["part_depth"], d_ref)
    tex_ref = projection.gather(idx, rgb[0][mask[0]])
    np.testing.assert_array_equal(r["part_texture"], tex_ref)
    # MDCN decoding, by hand
    with torch.no_grad():
        y = rec.nets["mdcn"](encoding.encode_depth(torch.from_numpy(d_ref))[None, :, None])
    np.testing.assert_allclose(r["mdcn_depth"], encoding.decode_depth(y[0, :, 0]).numpy(), atol=1e-6)
    # fused clouds: S_d and S_d+t share the geometry; S_dt is fuse() of the MTDCN maps
    cfg = fusion_for_resolution(fusion.FusionConfig(), W)
    np.testing.assert_array_equal(r["S_d"][:, :3], r["S_d+t"][:, :3])
    sdt = fusion.fuse(r["mtdcn_depth"], r["mtdcn_texture"], rows.K, rows.view_extrinsic, cfg)
    np.testing.assert_allclose(r["S_dt"], sdt, atol=1e-6)
    for m in ("S_d", "S_dt", "S_d+t", "P_d"):
        assert r[m].dtype == np.float32 and r[m].ndim == 2 and r[m].shape[1] == 6
    with pytest.raises(InputError, match="expect 32x32"):
        rec.reconstruct(np.zeros((64, 64, 3), np.uint8), np.ones((64, 64), bool))


def test_oracle_cloud_lies_on_the_ground_truth(smoke):
    rows = ModelRows(smoke, "test")
    it = rows[0]
    cloud = oracle(it["view_depth"], it["view_texture"], rows.K, rows.view_extrinsic,
                   fusion_for_resolution(fusion.FusionConfig(), 32))
    assert cloud.shape[1] == 6 and len(cloud) > 0.9 * (it["view_depth"] > 0).sum()
    d = metrics.nn_distances(cloud, it["points"])
    # 2000 stored points: their spacing, not the fusion, bounds the distance (pixel footprint 0.033)
    assert np.median(d) < 0.03


# ----------------------------------------------------------------------------
# evaluate


def test_evaluate_oracle_report(smoke, tmp_path):
    out = tmp_path / "report"
    rep = ev.evaluate(smoke, [], out, ev.EvaluateOptions(oracle=True, filter_ablation=True, progress=False))
    assert rep["methods"] == ["oracle", "P_d_gt"]
    md = (out / "metrics.md").read_text()
    assert "seen categories" in md and "unseen categories" in md
    for cat in ("chair", "table", "bed"):
        assert f"| {cat} |" in md
    assert "| category | oracle | P_d_gt |" in md and "Filter ablation" in md
    body = json.loads((out / "metrics.json").read_text())
    assert body["data"] == str(smoke.resolve()) and body["settings"]["oracle"] is True
    assert set(body["groups"]) == {"seen", "unseen"}
    assert set(body["groups"]["unseen"]["categories"]) == {"bed"}
    assert len(body["filter_ablation"]) == len(ev.ABLATION)
    recs = _read_csv(out / "metrics.csv")
    n = len(ModelRows(smoke, "test"))
    assert len(recs) == (2 + len(ev.ABLATION)) * n and body["n_models"] == n
    assert {r["method"] for r in recs} == {"oracle", "P_d_gt"} | {f"oracle/{a}" for a, _ in ev.ABLATION}
    for r in recs:
        assert math.isfinite(float(r["cd"])) and math.isfinite(float(r["cd_icp"]))
    # the table figures are the per-category means of the CSV rows, and "mean" their mean
    for g, grp in body["groups"].items():
        cats = grp["categories"]
        for c in cats:
            vals = [float(r["cd"]) for r in recs if r["category"] == c and r["method"] == "oracle"]
            assert cats[c]["oracle"]["cd"] == pytest.approx(np.mean(vals))
        # the paper's mean: over models (seen), over categories (unseen); the other beside it
        assert grp["mean_kind"] == ("categories" if g == "unseen" else "models")
        assert grp["mean"] == grp["means"][grp["mean_kind"]] and set(grp["means"]) == {"models", "categories"}
        assert grp["means"]["categories"]["oracle"]["cd"] == pytest.approx(
            np.mean([cats[c]["oracle"]["cd"] for c in cats]))
        assert grp["means"]["models"]["oracle"]["cd"] == pytest.approx(
            np.mean([float(r["cd"]) for r in recs if r["group"] == g and r["method"] == "oracle"]))
    # one CSV row against a direct computation
    rows = ModelRows(smoke, "test")
    it = rows[0]
    direct = metrics.chamfer(oracle(it["view_depth"], it["view_texture"], rows.K, rows.view_extrinsic,
                                    fusion_for_resolution(fusion.FusionConfig(), 32)), it["points"])
    row = next(r for r in recs if r["key"] == it["key"] and r["method"] == "oracle")
    assert float(row["cd"]) == pytest.approx(direct)
    # the filter ablation's full setting is the oracle column itself
    full = body["filter_ablation"]["vote+box+radius"]
    assert full["seen"]["cd"] == pytest.approx(body["groups"]["seen"]["means"]["categories"]["oracle"]["cd"])
    md = (out / "metrics.md").read_text()
    assert "| **mean over models** |" in md and "| mean over categories |" in md
    assert "seen categories: mean over models" in md


def test_oracle_chamfer_bound_at_128(tmp_path):
    """Oracle CD x 100 <= 1.0 on procedural shapes at 128 x 128 with 100,000 stored points.

    At the smoke set's 32 x 32 with 2,000 stored points the oracle CD is 2.4 to 4.6
    (pixel footprint 0.033, point spacing about 0.02): the sampling, not the
    fusion, dominates there. The procedural bed is left out: about 17 % of its
    sampled points lie on a surface that none of the 8 fixed views sees (CD 1.93).
    """
    from datagen.build import build
    from datagen.settings import BuildOptions
    from datagen.sources import catalogue_entry

    e = catalogue_entry("smoke")
    e["name"] = "oracle128"
    e["categories"] = {"seen": ["chair"], "unseen": ["table"]}
    e["source"] = dict(e["source"], per_category=1, per_category_unseen=1)
    e["render"] = dict(e["render"], resolution=128, points=100000, spp=4, views=1)
    build("oracle128", tmp_path / "data", BuildOptions(entry=e, quiet=True))
    rep = ev.evaluate(tmp_path / "data", [], None,
                      ev.EvaluateOptions(oracle=True, split="all", icp=False, progress=False))
    cds = [r["cd"] for r in rep["records"] if r["method"] == "oracle"]
    assert len(cds) == 2
    assert max(cds) <= 1.0, cds
    assert {"seen", "unseen"} <= set(rep["groups"])


def test_evaluate_tiny_runs_all_columns(smoke, runs, tmp_path):
    out = tmp_path / "rep"
    rc = evaluate_command.main(["--data", str(smoke), "--runs", str(runs["coord"]), str(runs["mdcn"]), str(runs["mtdcn"]),
                  "--out", str(out), "--oracle", "--no-icp", "--quiet"])
    assert rc == 0
    body = json.loads((out / "metrics.json").read_text())
    assert body["methods"] == ["S_dt", "S_d+t", "P_d", "S_d", "oracle", "P_d_gt"]
    assert set(body["runs"]) == {"coord", "mdcn", "mtdcn"}
    md = (out / "metrics.md").read_text()
    assert "| category | S_dt | S_d+t | P_d | S_d | oracle | P_d_gt |" in md
    recs = _read_csv(out / "metrics.csv")
    rows = ModelRows(smoke, "test")
    masks = {rows[i]["key"]: int(rows[i]["mask"][0].sum()) for i in range(len(rows))}
    for r in recs:
        if r["method"] == "P_d":
            assert int(r["n_pred"]) == masks[r["key"]]  # one point per silhouette pixel of view 0
        if r["method"] == "S_d":
            twin = next(q for q in recs if q["key"] == r["key"] and q["method"] == "S_d+t")
            assert twin["cd"] == r["cd"] and twin["n_pred"] == r["n_pred"]  # same geometry
        assert r["cd_icp"] == ""  # --no-icp
    assert all(math.isfinite(float(r["cd"])) for r in recs if r["empty_pred"] == "False")


def test_evaluate_cli_errors(smoke, runs, tmp_path, capsys):
    missing = tmp_path / "no-such-run"
    assert evaluate_command.main(["--data", str(smoke), "--runs", str(missing), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "no such run folder" in err and "Traceback" not in err
    empty = tmp_path / "unfinished"
    empty.mkdir()
    assert evaluate_command.main(["--data", str(smoke), "--runs", str(empty), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert str(empty) in err and "no model.ckpt" in err
    assert evaluate_command.main(["--data", str(tmp_path), "--oracle", "--out", str(tmp_path / "r")]) == 2
    assert "no manifest.yaml" in capsys.readouterr().err
    assert evaluate_command.main(["--data", str(smoke), "--runs", str(runs["mdcn"]), "--out", str(tmp_path / "r")]) == 2
    assert "coord" in capsys.readouterr().err
    assert evaluate_command.main(["--data", str(smoke), "--oracle", "--view", "5", "--out", str(tmp_path / "r")]) == 2
    assert "--view: 5 is out of range" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_aggregate_counts_empty_predictions():
    names = metric_names((0.01,))
    base = {"group": "seen", "method": "S_dt"}
    nan = float("nan")
    recs = [dict(base, category="a", cd=2.0, cd_icp=1.0, cd_sq=0.1, cd_sq_icp=0.1, n_pred=10, empty_pred=False,
                 **{"f@0.01": 0.5, "f_icp@0.01": 0.6}),
            dict(base, category="a", cd=nan, cd_icp=nan, cd_sq=nan, cd_sq_icp=nan, n_pred=0, empty_pred=True,
                 **{"f@0.01": 0.0, "f_icp@0.01": 0.0}),
            dict(base, category="b", cd=4.0, cd_icp=3.0, cd_sq=0.2, cd_sq_icp=0.2, n_pred=10, empty_pred=False,
                 **{"f@0.01": 1.0, "f_icp@0.01": 1.0})]
    g = aggregate(recs, ["S_dt"], names)["seen"]
    a = g["categories"]["a"]["S_dt"]
    assert a["cd"] == 2.0 and a["n_empty"] == 1 and a["n"] == 2 and a["f@0.01"] == 0.25
    # seen: the mean over models (the empty prediction left out of the CD, 0 in the F-score)
    assert g["mean_kind"] == "models" and g["mean"]["S_dt"]["cd"] == 3.0 and g["mean"]["S_dt"]["f@0.01"] == 0.5
    over_cats = g["means"]["categories"]["S_dt"]
    assert over_cats["cd"] == 3.0 and over_cats["f@0.01"] == 0.625
    # the same records weighted by given counts (as the 3D-R2N2 test split's), or over categories
    w = aggregate(recs, ["S_dt"], names, {"seen": "models"}, {"seen": {"a": 3, "b": 1}})["seen"]
    assert w["mean"]["S_dt"]["cd"] == 2.5 and w["weights"] == {"a": 3, "b": 1}
    c = aggregate(recs, ["S_dt"], names, {"seen": "categories"})["seen"]
    assert c["mean"]["S_dt"]["f@0.01"] == 0.625 and c["means"]["models"]["S_dt"]["f@0.01"] == 0.5
