"""Every recon command refuses each bad argument and bad file with one line, exit 2, no traceback.

Table-driven: each case names the command line of ``python -m recon`` (run in a
subprocess through tests/cliharness.py), the culprit the error line must name, and
the paths that must not exist afterwards. The subprocesses run a few at a time, once
per module; each parametrised test checks one case. The runs are untrained tiny nets
written with recon.train.checkpoint; the data is tests/shardfixtures.make_fake_build.
"""

from __future__ import annotations

import csv
import json
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from PIL import Image  # noqa: E402

from common.files import folder_lock  # noqa: E402
from recon.train import checkpoint as ck  # noqa: E402
from recon.nets import build_net  # noqa: E402
from tests.cliharness import assert_refused, refusal_tests, run  # noqa: E402
from tests.shardfixtures import as_schema_1, make_fake_build  # noqa: E402

RES = 32
TINY = dict(n_down=3, base=4, max_channels=16, dropout_inner=1)


def _run_folder(folder: Path, kind: str = "coord", net: dict | None = None) -> Path:
    """A finished run folder: ``model.ckpt`` of an untrained tiny net."""
    spec = dict(TINY) if kind == "coord" else dict(TINY, views=8)
    model = build_net(kind, **spec)
    ck.save_checkpoint(folder / "model.ckpt", ck.state_dict_to_tensors(model.state_dict(), "model."),
                       {"kind": kind, "net": spec if net is None else net, "resolution": [RES, RES]})
    return folder


def _flip_byte(path: Path) -> None:
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))


def _cases(tmp: Path) -> dict:
    """name -> (args, culprit, paths that must not be left)."""
    data = make_fake_build(tmp / "data", n_models=3, views=2, res=RES)
    old = as_schema_1(make_fake_build(tmp / "old", n_models=3, views=2, res=RES))
    afile = tmp / "afile.txt"
    afile.write_text("not a folder")
    nomanifest = tmp / "nomanifest"
    nomanifest.mkdir()
    coord = _run_folder(tmp / "coord")
    mdcn = _run_folder(tmp / "mdcn", "mdcn")
    corrupt = _run_folder(tmp / "corrupt")
    _flip_byte(corrupt / "model.ckpt")
    unknown_key = _run_folder(tmp / "unknown_key", net=dict(TINY, bogus=1))
    huge_net = _run_folder(tmp / "huge_net", net=dict(TINY, base=10**6))
    unfinished = tmp / "unfinished"
    unfinished.mkdir()
    # run folders to resume (one step of a real run, stopped by --max-epochs... here max_epochs=1 of 2):
    # one whose config.json is torn, one whose last.ckpt is corrupt
    from recon.train.config import TrainConfig
    from recon.train.loop import train

    cfg = TrainConfig(net_size=dict(TINY), epochs=2, decay_epochs=1, max_epochs=1, evaluate=False, quiet=True,
                      device="cpu")
    torn, badlast = tmp / "torn", tmp / "badlast"
    for folder in (torn, badlast):
        assert not train("coord", data, folder, cfg)["finished"]
    (torn / "config.json").write_text('{"kind": "coord", "conf')
    _flip_byte(badlast / "checkpoints" / "last.ckpt")
    meta_only = tmp / "meta_only"  # a last.ckpt that is a valid file but not a training state
    ck.save_checkpoint(meta_only / "checkpoints" / "last.ckpt", {"x": torch.zeros(1)}, {"kind": "coord"})
    locked = tmp / "locked"
    locked_s2 = tmp / "locked_s2"
    # images: the test render of a model, one over the default pixel cap (a 144 Mpx 1-bit PNG of a
    # few hundred kB: refused from its header, before it is decoded), a text file
    img = tmp / "in.png"
    Image.fromarray(np.full((RES, RES, 3), 90, np.uint8)).save(img)
    huge = tmp / "huge.png"
    Image.new("1", (12_000, 12_000)).save(huge)
    notimg = tmp / "notes.png"
    notimg.write_text("not an image")

    out = tmp / "out"
    ply = tmp / "cloud.ply"
    t = ["train", "coord", "--data", data, "--out", out, "--quiet", "--epochs", "2", "--n-down", "3", "--base", "4"]
    s = ["stage2", "--data", data, "--good", coord, "--bad", coord, "--out", out, "--device", "cpu"]
    e = ["evaluate", "--data", data, "--out", out, "--quiet"]
    ee = [*e, "--runs", coord]
    p = ["predict", img, "--runs", coord, "--out", ply]
    return {
        # train: numeric options, devices, paths, files of a run being resumed, the lock
        "train_batch_size_0": ([*t, "--batch-size", "0"], "--batch-size", (out,)),
        "train_threads_negative": ([*t, "--threads", "-1"], "--threads", (out,)),
        "train_save_every_negative": ([*t, "--save-every", "-1"], "--save-every", (out,)),
        "train_log_every_negative": ([*t, "--log-every", "-5"], "--log-every", (out,)),
        "train_epochs_0": ([*t, "--epochs", "0"], "--epochs", (out,)),
        "train_lr_0": ([*t, "--lr", "0"], "--lr", (out,)),
        "train_lr_nan": ([*t, "--lr", "nan"], "--lr", (out,)),
        "train_n_down_too_deep": ([*t, "--n-down", "9"], "--n-down", (out,)),
        "train_n_down_for_data": ([*t, "--n-down", "6"], "--n-down", (out,)),
        "train_device_foo": ([*t, "--device", "foo"], "--device", (out,)),
        "train_missing_option": (["train", "coord", "--data", data], "--out", ()),
        "train_data_missing": (["train", "coord", "--data", tmp / "nowhere", "--out", out], "nowhere", (out,)),
        "train_data_file": (["train", "coord", "--data", afile, "--out", out], str(afile), (out,)),
        "train_data_no_manifest": (["train", "coord", "--data", nomanifest, "--out", out], str(nomanifest), (out,)),
        "train_data_schema_1": ([*t[:3], old, *t[4:]], "rebuild the folder: python -m datagen build fake", (out,)),
        "train_out_file": ([*t[:4], "--out", afile], str(afile), ()),
        "train_torn_config": ([*t[:4], "--out", torn, *t[6:]], str(torn / "config.json"), ()),
        "train_corrupt_last": ([*t[:4], "--out", badlast, *t[6:]], str(badlast / "checkpoints" / "last.ckpt"), ()),
        "train_last_not_a_state": ([*t[:4], "--out", meta_only, *t[6:]], str(meta_only / "checkpoints" / "last.ckpt"),
                                   ()),
        "train_locked": ([*t[:4], "--out", locked, *t[6:]], str(locked), (locked / "config.json", locked / "checkpoints")),
        # stage2
        "stage2_corrupt_good": ([*s[:4], corrupt, *s[5:]], str(corrupt / "model.ckpt"), (out,)),
        "stage2_unknown_meta_key": ([*s[:5], "--bad", unknown_key, *s[7:]], "bogus", (out,)),
        "stage2_huge_net_meta": ([*s[:4], huge_net, *s[5:]], "'base'", (out,)),
        "stage2_mdcn_as_good": ([*s[:4], mdcn, *s[5:]], str(mdcn), (out,)),
        "stage2_missing_run": ([*s[:4], tmp / "norun", *s[5:]], "norun", (out,)),
        "stage2_unfinished_run": ([*s[:4], unfinished, *s[5:]], str(unfinished), (out,)),
        "stage2_device_foo": ([*s[:-1], "foo"], "--device", (out,)),
        "stage2_U_0": ([*s, "--U", "0"], "--U", (out,)),
        "stage2_U_huge": ([*s, "--U", "99"], "--U", (out,)),
        "stage2_batch_size_0": ([*s, "--batch-size", "0"], "--batch-size", (out,)),
        "stage2_rows_per_shard_0": ([*s, "--rows-per-shard", "0"], "--rows-per-shard", (out,)),
        "stage2_data_schema_1": ([*s[:2], old, *s[3:]], "schema_version 1", (out,)),
        "evaluate_data_schema_1": ([*ee[:2], old, *ee[3:]], "schema_version 1", (out,)),
        "stage2_out_file": ([*s[:7], "--out", afile, "--device", "cpu"], str(afile), ()),
        "stage2_out_is_data": ([*s[:7], "--out", data, "--device", "cpu"], str(data), ()),
        "stage2_locked": ([*s[:7], "--out", locked_s2, "--device", "cpu"], str(locked_s2),
                          (locked_s2 / "manifest.yaml", locked_s2 / "shard-00000.h5")),
        # evaluate
        "evaluate_out_file": ([*e[:3], "--out", afile, "--oracle"], str(afile), ()),
        "evaluate_limit_0": ([*ee, "--limit", "0"], "--limit", (out,)),
        "evaluate_batch_size_0": ([*ee, "--batch-size", "0"], "--batch-size", (out,)),
        "evaluate_view_negative": ([*ee, "--view", "-1"], "--view", (out,)),
        "evaluate_view_out_of_range": ([*ee, "--view", "5"], "--view", (out,)),
        "evaluate_U_0": ([*ee, "--U", "0"], "--U", (out,)),
        "evaluate_device_foo": ([*ee, "--device", "foo"], "--device", (out,)),
        "evaluate_corrupt_run": ([*e, "--runs", corrupt], str(corrupt / "model.ckpt"), (out,)),
        "evaluate_unknown_meta_key": ([*e, "--runs", unknown_key], "bogus", (out,)),
        "evaluate_two_coord_runs": ([*e, "--runs", coord, coord], str(coord), (out,)),
        "evaluate_no_runs": (e, "--runs", (out,)),
        "evaluate_unknown_split": ([*ee, "--split", "nosuch"], "--split", (out,)),
        "evaluate_data_missing": (["evaluate", "--data", tmp / "nowhere", "--out", out, "--oracle"], "nowhere",
                                  (out,)),
        # predict
        "predict_image_over_cap": (["predict", huge, *p[2:]], str(huge), (ply, ply.with_suffix(".png"))),
        "predict_image_not_image": (["predict", notimg, *p[2:]], str(notimg), (ply,)),
        "predict_mask_missing": ([*p, "--mask", tmp / "nomask.png"], "nomask.png", (ply,)),
        "predict_tolerance_huge": ([*p, "--tolerance", "300"], "--tolerance", (ply,)),
        "predict_device_foo": ([*p, "--device", "foo"], "--device", (ply,)),
        "predict_out_folder": ([*p[:4], "--out", nomanifest], str(nomanifest), ()),
        "predict_out_under_file": ([*p[:4], "--out", afile / "c.ply"], str(afile / "c.ply"), ()),
        "predict_corrupt_run": (["predict", img, "--runs", corrupt, "--out", ply], str(corrupt / "model.ckpt"),
                                (ply,)),
        "predict_unknown_meta_key": (["predict", img, "--runs", unknown_key, "--out", ply], "bogus", (ply,)),
        "predict_no_coord_run": (["predict", img, "--runs", mdcn, "--out", ply], "--runs", (ply,)),
        "unknown_command": (["paint"], "paint", ()),
    }


#: Cases run with an environment of their own.
ENV = {"predict_small_cap": {"DENSEPC_MAX_IMAGE_PIXELS": "100"}}  # a 32 x 32 image over a cap of 100 pixels


CASE_NAMES = [
    "train_batch_size_0", "train_threads_negative", "train_save_every_negative", "train_log_every_negative",
    "train_epochs_0", "train_lr_0", "train_lr_nan",
    "train_n_down_too_deep", "train_n_down_for_data", "train_device_foo", "train_missing_option",
    "train_data_missing", "train_data_file", "train_data_no_manifest", "train_data_schema_1",
    "train_out_file",
    "train_torn_config", "train_corrupt_last", "train_last_not_a_state", "train_locked",
    "stage2_corrupt_good", "stage2_unknown_meta_key", "stage2_huge_net_meta", "stage2_mdcn_as_good",
    "stage2_missing_run", "stage2_unfinished_run", "stage2_device_foo", "stage2_U_0", "stage2_U_huge",
    "stage2_batch_size_0", "stage2_rows_per_shard_0", "stage2_data_schema_1", "evaluate_data_schema_1",
    "stage2_out_file", "stage2_out_is_data",
    "stage2_locked",
    "evaluate_out_file", "evaluate_limit_0", "evaluate_batch_size_0",
    "evaluate_view_negative", "evaluate_view_out_of_range", "evaluate_U_0", "evaluate_device_foo",
    "evaluate_corrupt_run", "evaluate_unknown_meta_key", "evaluate_two_coord_runs", "evaluate_no_runs",
    "evaluate_unknown_split", "evaluate_data_missing",
    "predict_image_over_cap", "predict_small_cap", "predict_image_not_image",
    "predict_mask_missing", "predict_tolerance_huge", "predict_device_foo", "predict_out_folder",
    "predict_out_under_file", "predict_corrupt_run", "predict_unknown_meta_key", "predict_no_coord_run",
    "unknown_command",
]

def _run_cases(tmp_path_factory, selected) -> tuple:
    tmp = tmp_path_factory.mktemp("recon-cli")
    cases = _cases(tmp)
    img, ply = tmp / "in.png", tmp / "cloud.ply"
    cases["predict_small_cap"] = (["predict", img, "--runs", tmp / "coord", "--out", ply], str(img), (ply,))
    before = {name: sorted(os.listdir(tmp / name)) for name in ("torn", "badlast", "meta_only")}
    todo = {k: v for k, v in cases.items() if k in selected}
    with folder_lock(tmp / "locked", "test"), folder_lock(tmp / "locked_s2", "test"), ThreadPoolExecutor(2) as pool:
        procs = dict(zip(todo, pool.map(lambda kv: run("recon", *kv[1][0], env=ENV.get(kv[0])), todo.items())))
    return tmp, cases, procs, before


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    # every case is a subprocess that imports torch (about 2 s of CPU); two run at a time
    return _run_cases(tmp_path_factory, CASE_NAMES)


test_refused_with_one_line, test_table_covers_every_case = refusal_tests(CASE_NAMES)


def test_refused_resumes_left_their_folders_as_they_were(results):
    tmp, _, _, before = results
    for name, listing in before.items():
        assert sorted(os.listdir(tmp / name)) == listing, name
    assert (tmp / "torn" / "config.json").read_text() == '{"kind": "coord", "conf'


def test_the_cap_refusal_says_how_to_raise_it(results):
    _, _, procs, _ = results
    line = assert_refused(procs["predict_image_over_cap"], "huge.png")
    assert "too large" in line and "144,000,000 pixels" in line and "DENSEPC_MAX_IMAGE_PIXELS" in line


def test_debug_shows_the_traceback(results):
    tmp, _, _, _ = results
    proc = run("recon", "evaluate", "--data", tmp / "data", "--oracle", "--out", tmp / "afile.txt", "--debug")
    assert proc.returncode != 0 and "Traceback" in proc.stderr and "InputError" in proc.stderr


# ----------------------------------------------------------------------------
# files written complete-or-not-at-all, and leftovers of killed runs


def test_train_cleans_leftover_temporaries(tmp_path):
    from recon.train.config import TrainConfig
    from recon.train.loop import train

    data = make_fake_build(tmp_path / "data", n_models=3, views=2, res=RES)
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    leftovers = [run_dir / "checkpoints" / ".last.ckpt.tmp-4242",         # the name earlier versions used
                 run_dir / "checkpoints" / ".tmp-last.ckpt.abc123.ckpt",  # common.files.atomic_path's
                 run_dir / ".tmp-config.json.xyz.json"]
    for p in leftovers:
        p.write_bytes(b"half a file")
    res = train("coord", data, run_dir, TrainConfig(net_size=dict(TINY), max_steps=1, evaluate=False, quiet=True,
                                                  device="cpu"))
    assert res["finished"]
    assert [p for p in leftovers if p.exists()] == []
    names = sorted(p.name for p in run_dir.rglob("*"))
    assert not [n for n in names if ".tmp" in n], names
    json.loads((run_dir / "config.json").read_text())  # complete


class _Unprintable:
    def __str__(self):
        raise RuntimeError("disk full, say")


def test_a_failed_report_write_keeps_the_old_report(tmp_path):
    from recon.evaluation import report, scoring as ev

    rep = ev.evaluate(make_fake_build(tmp_path / "data", n_models=3, views=2, res=RES), [], None,
                      ev.EvaluateOptions(oracle=True, split="all", icp=False, progress=False))
    out = tmp_path / "rep"
    report.write_report(rep, rep["records"], out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    bad = [dict(rep["records"][0], key=_Unprintable())] + rep["records"]
    with pytest.raises(RuntimeError, match="disk full"):
        report.write_report(rep, bad, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing torn, no temporary left
    assert len(list(csv.DictReader(open(out / "metrics.csv")))) == len(rep["records"])
