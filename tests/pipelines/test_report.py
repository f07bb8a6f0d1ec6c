"""pipelines.report on a small but real pipeline folder.

The module fixture writes the demo's layout from real pieces: a schema-complete
fake build (tests.shardfixtures, 9 models, 3 categories of which ``bed`` is
unseen), tiny coord runs trained for 2 epochs and MDCN / MTDCN runs for 30, a stage-2 folder,
``recon.evaluation`` output with and without ``--oracle``, example predictions
(pipelines.examples.write_examples) and a state.json.
"""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

pytest.importorskip("torch")

from common import camera  # noqa: E402
from datagen import shards
from pipelines import report as rp  # noqa: E402
from tests.shardfixtures import make_fake_build  # noqa: E402

TINY_NET = dict(n_down=3, base=4, max_channels=16, dropout_inner=1)
CATS = ("chair", "table", "bed")
SPLITS = ["train"] * 6 + ["test"] * 3  # one test model per category (rows 6, 7, 8)
STATE = {"steps": {"build": {"status": "done", "seconds": 12.5, "peak_rss_mb": 812.0},
                   "train-coord-good": {"status": "done", "seconds": 301.0, "peak_rss_mb": 1500.0},
                   "evaluate": {"status": "failed", "seconds": 2.0, "error": "ValueError: boom"}}}


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    from pipelines.examples import write_examples
    from recon.evaluation.scoring import EvaluateOptions, evaluate
    from recon.data.stage2_build import make_stage2
    from recon.train.config import TrainConfig
    from recon.train.loop import train

    out = tmp_path_factory.mktemp("pipeline")
    data = make_fake_build(out / "data", n_models=9, views=2, res=32, categories=CATS, splits=SPLITS)
    m = shards.read_manifest(data).plain()
    m["categories"] = {"seen": ["chair", "table"], "unseen": ["bed"]}  # the catalogue's form
    shards.write_manifest(data, m)
    runs = out / "runs"
    for name, views in (("coord_good", "all"), ("coord_bad", "one")):
        train("coord", data, runs / name, TrainConfig(net_size=dict(TINY_NET), epochs=2, decay_epochs=1,
                                                      batch_size=4, views=views, device="cpu", quiet=True))
    make_stage2(data, runs / "coord_good", runs / "coord_bad", out / "stage2")
    for kind in ("mdcn", "mtdcn"):
        train(kind, out / "stage2", runs / kind, TrainConfig(net_size=dict(TINY_NET), epochs=30, decay_epochs=15,
                                                             batch_size=2, device="cpu", quiet=True))
    nets = [runs / "coord_good", runs / "mdcn", runs / "mtdcn"]
    evaluate(data, nets, out / "eval", EvaluateOptions(progress=False))
    evaluate(data, [], out / "oracle", EvaluateOptions(oracle=True, filter_ablation=True, progress=False))
    write_examples(data, nets, out / "predict", n=2)
    (out / "state.json").write_text(json.dumps(STATE))
    return out


@pytest.fixture(scope="module")
def written(out):
    return rp.write_report(out), (out / "report.md").read_text()


def test_report_is_complete_and_clean(out, written):
    path, text = written
    assert path == out / "report.md"
    for n in range(1, 9):
        assert re.search(rf"^## {n}\. ", text, re.M), f"section {n} missing"
    assert "Not available" not in text
    refs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert {"report_training.png", "report_example_0.png", "report_example_1.png", "report_data_0.png"} <= set(refs)
    for r in refs:
        assert (out / r).is_file()
    assert rp.check_report(out) == []


def test_numbers_come_from_the_artefacts(out, written):
    _, text = written
    ev = json.loads((out / "eval" / "metrics.json").read_text())
    for g, cat in (("seen", "chair"), ("unseen", "bed")):
        fig = ev["groups"][g]["categories"][cat]["S_d+t"]
        assert f"{fig['cd']:.2f} ({fig['cd_icp']:.2f})" in text
    seen = ev["groups"]["seen"]["mean"]
    ratio = seen["P_d"]["cd"] / seen["S_d+t"]["cd"]
    line = next(ln for ln in text.splitlines() if ln.startswith("| ratio P_d / S_d+t"))
    assert f"{ratio:.2f}" in line
    cats = ev["groups"]["seen"]["categories"]
    ratios = {c: f["P_d"]["cd"] / f["S_d+t"]["cd"] for c, f in cats.items()}
    halved = sum(r >= 2 for r in ratios.values())
    assert f"- seen: {halved} of {len(cats)} categories at 2x or more" in text
    low = min(ratios, key=ratios.get)
    assert f"the smallest ratio {ratios[low]:.2f} ({low})" in text
    # each table says which mean it prints: the paper's in bold, the other below; where every
    # category has as many models (the demo's test split) the two are the same figures
    assert "| **mean over models** |" in text and "| **mean over categories** |" in text
    for g, grp in ev["groups"].items():
        if len({f["S_d+t"]["n"] for f in grp["categories"].values()}) == 1 and not grp["mean"]["S_d+t"]["n_empty"]:
            assert grp["means"]["models"]["S_d+t"]["cd"] == pytest.approx(grp["means"]["categories"]["S_d+t"]["cd"])
    orc = json.loads((out / "oracle" / "metrics.json").read_text())
    assert f"{orc['groups']['unseen']['mean']['oracle']['cd']:.2f}" in text
    abl = orc["filter_ablation"]["vote+box+radius"]["seen"]
    assert "| vote+box+radius | " in text and f"{abl['cd']:.2f} ({abl['cd_icp']:.2f})" in text
    gap = shards.read_manifest(out / "stage2")["gap"]
    assert f"{gap['figures']['train_bad']['coord_l1']:.4f}" in text
    # the dataset table counts the shards' rows: 2 train + 1 test per category
    assert "| chair | seen | 2 | 1 |" in text and "| bed | unseen | 2 | 1 |" in text
    # timings and the failed step
    assert "| build | done | 12s | 812 |" in text  # 12.5 s: common.format.duration
    assert "| train-coord-good | done | 5m01s | 1500 |" in text
    assert "ValueError: boom" in text


def test_example_files_follow_the_one_layout(out):
    from pipelines.examples import EXAMPLE_KEYS, read_example

    index = json.loads((out / "predict" / "examples.json").read_text())
    # spread over the categories, sorted by name: one test model each of bed and chair
    assert [(e["file"], e["category"]) for e in index] == [("example_0", "bed"), ("example_1", "chair")]
    for e in index:
        p = out / "predict" / f"{e['file']}.npz"
        with np.load(p) as z:
            assert sorted(z.files) == sorted(EXAMPLE_KEYS)
        z = read_example(p)
        assert (z["key"], z["category"]) == (e["key"], e["category"])
        H, W = z["mask"].shape
        shapes = {"rgb": ((H, W, 3), np.uint8), "mask": ((H, W), bool), "coord_pred": ((H, W, 3), np.float32),
                  "coord_gt": ((H, W, 3), np.float32), "part_depth": ((8, H, W), np.float32),
                  "mdcn_depth": ((8, H, W), np.float32), "mtdcn_texture": ((8, H, W, 3), np.uint8),
                  "view_depth": ((8, H, W), np.float32)}
        for k, (shape, dtype) in shapes.items():
            assert (z[k].shape, z[k].dtype) == (shape, dtype), k
        for k in ("cloud", "partial", "gt_points"):
            assert z[k].ndim == 2 and z[k].shape[1] == 6 and z[k].dtype == np.float32, k
        assert len(z["partial"]) > 0 and len(z["gt_points"]) > 0
        assert (out / "predict" / f"{e['file']}.ply").is_file() and (out / "predict" / f"{e['file']}.png").is_file()


def test_an_example_of_another_layout_is_refused_in_one_line(out, tmp_path):
    from pipelines.examples import read_example

    part = tmp_path / "old"
    shutil.copytree(out / "data", part / "data")
    (part / "predict").mkdir()
    z = dict(np.load(out / "predict" / "example_0.npz"))
    for k in ("coord_gt", "view_depth", "partial"):  # not in the files the paper pipeline wrote before
        del z[k]
    np.savez(part / "predict" / "example_0.npz", **z)
    with pytest.raises(ValueError, match="no coord_gt, view_depth, partial.*rerun"):
        read_example(part / "predict" / "example_0.npz")
    text = rp.write_report(part).read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("Not available: example example_0.npz"))
    assert "another layout" in line and "rerun the step that writes the examples" in line
    assert "report_example_0.png" not in text and rp.check_report(part) == []


def test_dataset_summary_counts(out):
    info = rp.dataset_summary(out / "data")
    assert info["counts"] == {c: {"train": 2, "test": 1} for c in CATS}
    assert info["group"] == {"chair": "seen", "table": "seen", "bed": "unseen"}
    assert info["resolution"] == 32 and info["views"] == 2 and info["n_models"] == 9


def test_missing_artefacts_say_not_available(out, tmp_path):
    part = tmp_path / "partial"
    shutil.copytree(out / "data", part / "data")
    text = rp.write_report(part).read_text()
    for what in ("training runs", "evaluation tables", "the ablation", "the oracle", "the stage-2 gap",
                 "example reconstructions", "timings"):
        assert f"Not available: {what}" in text, what
    assert rp.check_report(part) == []
    # an example without completed views (no completion nets): drawn without those rows
    z = dict(np.load(out / "predict" / "example_0.npz"))
    z.update(mdcn_depth=np.zeros(0), mtdcn_texture=np.zeros(0))
    (part / "predict").mkdir()
    np.savez(part / "predict" / "example_0.npz", **z)
    text = rp.write_report(part).read_text()
    assert "![" + str(z["key"]) + "](report_example_0.png)" in text
    assert rp.check_report(part) == []
    empty = tmp_path / "empty"
    empty.mkdir()
    text = rp.write_report(empty).read_text()
    assert "Not available: the dataset" in text
    assert rp.check_report(empty) == []


def test_check_report_finds_problems(out, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    rp.write_report(bad)
    (bad / "report_training.png").unlink()
    js = (bad / "oracle" / "metrics.json").read_text()
    (bad / "oracle" / "metrics.json").write_text(js.replace('"cd": ', '"cd": NaN, "x": ', 1))
    problems = rp.check_report(bad)
    assert any("report_training.png" in p for p in problems)
    assert any("non-finite" in p and "oracle" in p for p in problems)
    md = bad / "report.md"
    md.write_text(md.read_text() + "\n| x | nan |\n")
    assert any("line" in p and "nan" in p for p in rp.check_report(bad))


def test_render_points_known_answer():
    res = 32
    E = camera.look_at(np.array([0.0, 0.0, -2.0]))
    near = np.array([[0.011, 0.017, 0.0, 1.0, 0.0, 0.0]])  # off pixel borders
    (u, v), = camera.project(near[:, :3], camera.intrinsics(res), E)[0]
    u, v = int(np.floor(u)), int(np.floor(v))
    img = rp.render_points(near, E, res)
    hit = np.argwhere(np.any(img != 255, axis=-1))
    assert sorted(map(tuple, hit)) == [(v, u), (v, u + 1), (v + 1, u), (v + 1, u + 1)]
    assert (img[v, u] == (255, 0, 0)).all()
    # a green point behind the red one (same pixel, farther) loses the z-test
    both = np.concatenate([near, [[0.011, 0.017, 0.3, 0.0, 1.0, 0.0]]])
    assert (rp.render_points(both, E, res)[v, u] == (255, 0, 0)).all()
    assert (rp.render_points(both[::-1], E, res)[v, u] == (255, 0, 0)).all()
    assert (rp.render_points(np.zeros((0, 6)), E, res) == 255).all()
    with pytest.raises(ValueError, match="points must be"):
        rp.render_points(np.zeros((3, 4)), E, res)
