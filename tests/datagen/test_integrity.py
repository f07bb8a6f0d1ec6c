"""Locks, resume and checksums: two builds into one folder, a tampered shard, verify --no-checksums,
the readers' lazy check, a shard task that runs twice."""

from __future__ import annotations

import logging
import shutil
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from datagen import shards
from datagen.build import build
from datagen.settings import BuildOptions
from datagen.shards.verify import verify
from tests.cliharness import ROOT, assert_refused, run
from tests.datagen.test_build import read_all
from tests.shardfixtures import make_fake_build


def _same(a, b):
    ra, rb = read_all(a), read_all(b)
    assert ra.keys() == rb.keys()
    for k in ra:
        for name in ra[k]:
            np.testing.assert_array_equal(ra[k][name], rb[k][name], err_msg=f"{k} {name}")


def test_second_build_into_the_same_folder_is_refused(tmp_path, catalogue, reference):
    out = tmp_path / "tiny"
    cmd = [sys.executable, "-m", "datagen", "build", "tiny", "--out", str(out), "--catalogue", str(catalogue), "--quiet"]
    first = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        lock = out / ".lock"
        while not (lock.exists() and lock.read_text()) and first.poll() is None and time.time() < deadline:
            time.sleep(0.02)
        assert first.poll() is None, "the first build ended before the second started"
        second = run("datagen", "build", "tiny", "--out", out, "--catalogue", catalogue, "--quiet")
        line = assert_refused(second, str(out))
        assert f"pid {first.pid}" in line and "build tiny" in line, line
    finally:
        _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err[-2000:]
    assert verify(out) == []
    _same(out, reference)


def test_tampered_shard_is_rebuilt_on_resume(tmp_path, catalogue, reference, caplog):
    out = tmp_path / "tiny"
    shutil.copytree(reference, out)
    with h5py.File(out / "shard-00000.h5", "a") as f:
        keys = f["key"][()]
        f["key"][0] = keys[1]  # a key changed on disk: same plan_hash, other contents
    assert any("sha256" in p for p in verify(out))
    with caplog.at_level(logging.WARNING, logger="datagen.build"):
        build("tiny", out, BuildOptions(catalogue=catalogue, quiet=True))
    assert any("shard-00000.h5: rebuilding it: its sha256" in r.getMessage() for r in caplog.records), caplog.text
    assert verify(out) == []
    _same(out, reference)


def test_shard_with_other_keys_is_rebuilt_even_with_a_matching_manifest(tmp_path, catalogue, reference, caplog):
    """A shard altered *and* re-recorded in the manifest (its sha256 matches) is still rebuilt: its keys."""
    import yaml

    out = tmp_path / "tiny"
    shutil.copytree(reference, out)
    path = out / "shard-00001.h5"
    with h5py.File(path, "a") as f:
        f.attrs["planned_keys"] = '["x/1", "x/2", "x/3"]'
    m = yaml.safe_load((out / "manifest.yaml").read_text())
    m["shards"][1]["sha256"] = shards.sha256_file(path)
    m["shards"][1]["bytes"] = path.stat().st_size
    shards.write_manifest(out, m)
    with caplog.at_level(logging.WARNING, logger="datagen.build"):
        build("tiny", out, BuildOptions(catalogue=catalogue, quiet=True))
    assert any("shard-00001.h5: rebuilding it" in r.getMessage() for r in caplog.records), caplog.text
    _same(out, reference)


def test_leftovers_of_killed_runs_are_cleaned(tmp_path, catalogue, reference):
    out = tmp_path / "tiny"
    shutil.copytree(reference, out)
    junk = [out / "shard-00002.h5.partial-abc123", out / ".tmp-manifest.yaml.xyz", out / "shard-00000.h5.partial"]
    for p in junk:
        p.write_bytes(b"half")
    (out / "shard-00001.h5.partial-dir").mkdir()
    assert any("leftover" in p for p in verify(out))
    build("tiny", out, BuildOptions(catalogue=catalogue, quiet=True))
    assert not any(p.exists() for p in junk) and not (out / "shard-00001.h5.partial-dir").exists()
    assert verify(out) == []


def test_build_refuses_a_folder_of_other_files(tmp_path, catalogue):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    proc = run("datagen", "build", "tiny", "--out", out, "--catalogue", catalogue, "--quiet")
    assert_refused(proc, str(out))
    assert (out / "notes.txt").read_text() == "keep" and sorted(p.name for p in out.iterdir()) == [".lock", "notes.txt"]


# ---------------------------------------------------------------------------- checksums


@pytest.fixture
def fake(tmp_path):
    return make_fake_build(tmp_path / "fake", n_models=4, views=2, res=16)


def _alter(folder, fn):
    with h5py.File(folder / "shard-00000.h5", "a") as f:
        fn(f)


@pytest.mark.parametrize("change, culprit", [
    (lambda f: f["key"].__setitem__(0, "chair/other"), "dataset 'key'"),
    (lambda f: f["split"].__setitem__(1, "test" if f["split"][1] != b"test" else "train"), "dataset 'split'"),
    (lambda f: f.create_dataset("silhouette_iou", data=np.full(len(f["key"]), 0.77, np.float32))
     if "silhouette_iou" not in f else None, None),
    (lambda f: f.attrs.__setitem__("resolution", 17), "attribute 'resolution'"),
    (lambda f: f.attrs.__setitem__("K", np.asarray(f.attrs["K"]) * 1.01), "attribute 'K'"),
])
def test_verify_without_checksums_catches_changed_strings_values_and_attributes(fake, change, culprit):
    assert verify(fake, checksums=False) == []
    _alter(fake, change)
    problems = verify(fake, checksums=False)
    if culprit is None:  # a dataset added after writing
        assert any("not covered" in p for p in problems), problems
    else:
        assert any(culprit in p and "shard-00000.h5" in p for p in problems), problems


def test_verify_without_checksums_catches_a_changed_1d_value(tmp_path):
    cols = {"key": ["a/1", "a/2"], "category": ["a", "a"], "split": ["train", "test"],
            "silhouette_iou": np.array([0.77, 0.9], np.float32)}
    path = tmp_path / "shard-00000.h5"
    shards.write_shard(path, cols, {"K": np.eye(3)})
    with shards.open_shard(path) as f:
        assert shards.checksum_problems(f, path) == []
    with h5py.File(path, "a") as f:
        f["silhouette_iou"][0] = np.float32(2.6e38)
    with shards.open_shard(path) as f:
        problems = shards.checksum_problems(f, path)
    assert problems == ["shard-00000.h5: dataset 'silhouette_iou' does not match its checksum (altered)"]


def test_verify_checks_planned_shards_counts_and_file_names(fake):
    import yaml

    m = yaml.safe_load((fake / "manifest.yaml").read_text())
    gone = m["shards"].pop()
    (fake / gone["file"]).unlink()
    m["shards_planned"] = 2
    m["shards"].append({"file": "../outside.h5", "rows": 1, "sha256": "0" * 64, "bytes": 1})
    shards.write_manifest(fake, m)
    (fake.parent / "outside.h5").write_bytes(b"not opened")
    problems = verify(fake)
    assert any("shard-00001.h5: planned but not listed" in p for p in problems), problems
    assert any("'../outside.h5'" in p and "not opened" in p for p in problems), problems


def test_a_shard_without_checksums_is_a_problem(fake):
    """Every shard of this schema carries its checksums: one without them was altered."""
    path = fake / "shard-00000.h5"
    with h5py.File(path, "a") as f:
        del f.attrs[shards.CHECKSUMS_ATTR]
    import yaml

    m = yaml.safe_load((fake / "manifest.yaml").read_text())
    m["shards"][0]["sha256"], m["shards"][0]["bytes"] = shards.sha256_file(path), path.stat().st_size
    shards.write_manifest(fake, m)
    assert verify(fake) == ["shard-00000.h5: attribute 'checksums' is missing (removed after writing)"]
    from recon.data.datasets import ModelRows

    rows = ModelRows(fake, skip_unreadable=True)
    assert len(rows) == 2  # the other shard's rows; this one is refused when indexed


def test_readers_refuse_an_altered_shard_once_checked(fake):
    from recon.data.datasets import ModelRows

    _alter(fake, lambda f: f["points"].__setitem__(0, f["points"][0] * 2))
    rows = ModelRows(fake)
    with pytest.raises(shards.ShardError, match=r"shard-00000\.h5.*'points' does not match its checksum"):
        rows[0]
    assert rows[3]["rgb"].shape[0] == 2  # the other shard still reads


def test_a_shard_written_twice_is_published_once(tmp_path):
    cols = {"key": ["a/1"], "category": ["a"], "split": ["train"], "v": np.arange(6, dtype=np.float32).reshape(1, 6)}
    path = tmp_path / "shard-00000.h5"
    first = shards.write_shard(path, cols, replace=False)
    again = shards.write_shard(path, cols, replace=False)  # a Dask task that ran twice
    assert again["sha256"] == first["sha256"] == shards.sha256_file(path)
    other = {**cols, "v": cols["v"] + 1}
    with pytest.raises(shards.ShardError, match="other contents"):
        shards.write_shard(path, other, replace=False)
    assert shards.sha256_file(path) == first["sha256"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shard-00000.h5"]  # no temporaries left


def test_verify_knows_stage2_folders(tmp_path, monkeypatch):
    """A real stage-2 folder (recon.data.stage2_build with stand-in nets) verifies clean; a shard deleted
    together with its manifest entry does not."""
    import yaml

    from recon.data import stage2_build as stage2
    from tests.recon.test_stage2 import Oracle

    src = make_fake_build(tmp_path / "b", n_models=6, views=2, res=24)
    nets = {"good": Oracle(src), "bad": Oracle(src, noise=0.03)}
    monkeypatch.setattr(stage2, "load_net", lambda run, device: (nets[str(run)], {"run": str(run)}))
    out = tmp_path / "s2"
    stage2.make_stage2(src, "good", "bad", out, stage2.Stage2Options(U=5, batch_size=3, rows_per_shard=4))
    assert verify(out) == []
    m = yaml.safe_load((out / "manifest.yaml").read_text())
    gone = m["shards"].pop()
    (out / gone["file"]).unlink()
    shards.write_manifest(out, m)
    problems = verify(out)
    assert any("rows per split" in p for p in problems), problems


def test_publish_without_hard_links_falls_back_to_rename(tmp_path, monkeypatch):
    """On a file system that refuses hard links the shard is still published once."""
    import errno
    import os

    def no_links(*_):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_links)
    cols = {"key": np.array(["a/1", "a/2"], dtype=object), "x": np.arange(6, dtype=np.float32).reshape(2, 3)}
    path = tmp_path / "shard-00000.h5"
    info = shards.write_shard(path, cols, {"schema_version": shards.SCHEMA_VERSION}, replace=False)
    assert path.is_file() and info["rows"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shard-00000.h5"]
    again = shards.write_shard(path, cols, {"schema_version": shards.SCHEMA_VERSION}, replace=False)
    assert again["sha256"] == info["sha256"]
