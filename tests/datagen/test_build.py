"""Dataset builds: determinism across jobs and backends, resume after SIGKILL, failures, verify."""

import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from datagen import shards
from datagen.build import build
from datagen.settings import BuildOptions
from datagen.shards.verify import verify
from tests import meshfixtures

TINY_RENDER = {"views": 2, "resolution": 32, "spp": 4, "points": 1000, "shard_size": 3, "seed": 5}


def write_catalogue(path: Path, folder_root: Path | None = None) -> Path:
    data = {
        "schema_version": 1,
        "defaults": {"splits": {"rule": "sha256", "test_fraction": 0.2, "val_fraction": 0.0, "unseen": "test"},
                     "render": {"U": 50, "elevation_range": [-30, 60], "gt_method": "dense"}},
        "datasets": {
            "tiny": {"description": "tiny procedural set", "source": {"type": "procedural", "seed": 1, "per_category": 3,
                                                                      "per_category_unseen": 1},
                     "categories": {"seen": ["chair", "car"], "unseen": ["bed"]}, "render": dict(TINY_RENDER)},
        },
    }
    if folder_root is not None:
        data["datasets"]["meshes"] = {
            "description": "a folder of meshes", "source": {"type": "folder", "root": str(folder_root)},
            "categories": {"seen": ["good", "bad"]}, "render": dict(TINY_RENDER)}
    path.write_text(yaml.safe_dump(data))
    return path


def read_all(folder: Path) -> dict:
    m = shards.read_manifest(folder)
    out = {}
    for s in m["shards"]:
        with shards.open_shard(folder / s["file"]) as f:
            keys = shards.decode_strings(f["key"][:])
            for i, k in enumerate(keys):
                out[k] = {name: f[name][i] for name in f if name not in ("key", "category", "split")}
    return out


def assert_same_dataset(a: Path, b: Path, bitwise: bool = True):
    ma, mb = shards.read_manifest(a), shards.read_manifest(b)
    assert [s["rows"] for s in ma["shards"]] == [s["rows"] for s in mb["shards"]]
    if bitwise:
        # every dataset and attribute bit for bit (the files' bytes can differ in HDF5 metadata)
        for sa, sb in zip(ma["shards"], mb["shards"]):
            with shards.open_shard(a / sa["file"]) as fa, shards.open_shard(b / sb["file"]) as fb:
                assert sorted(fa.attrs) == sorted(fb.attrs)
                for k in fa.attrs:
                    assert np.array_equal(fa.attrs[k], fb.attrs[k]), (sa["file"], k)
                assert sorted(fa) == sorted(fb)
                for n in fa:
                    x, y = fa[n][:], fb[n][:]
                    assert x.dtype == y.dtype and x.shape == y.shape, (sa["file"], n)
                    if x.dtype.kind == "O":
                        assert list(x) == list(y), (sa["file"], n)
                    else:
                        assert x.tobytes() == y.tobytes(), (sa["file"], n)
    ra, rb = read_all(a), read_all(b)
    assert sorted(ra) == sorted(rb)
    for k in ra:
        for name in ra[k]:
            np.testing.assert_array_equal(ra[k][name], rb[k][name], err_msg=f"{k} {name}")


def test_reference_build_is_sound(reference):
    m = shards.read_manifest(reference)
    assert m["complete"] and not m["failures"]
    assert sum(s["rows"] for s in m["shards"]) == 7
    assert len(m["shards"]) == 3  # 7 models, 3 per shard
    assert verify(reference) == []
    splits = {}
    for k, c in m["counts"].items():
        splits[k] = c
    assert splits["bed"] == {"test": 1}
    assert m["mitsuba"]["variant"] in ("llvm_ad_rgb", "scalar_rgb")
    assert not list(reference.glob("*.partial"))


def test_jobs_do_not_change_the_dataset(tmp_path, catalogue, reference):
    """Two workers, recycled after every shard, give the bit-identical dataset of one."""
    out = tmp_path / "j2"
    build("tiny", out, BuildOptions(catalogue=catalogue, jobs=2, quiet=True, recycle=1))
    assert_same_dataset(reference, out)


def test_dask_local_cluster_gives_the_same_dataset(tmp_path, catalogue, reference):
    pytest.importorskip("dask.distributed")
    out = tmp_path / "dask"
    build("tiny", out, BuildOptions(catalogue=catalogue, jobs=2, backend="dask", quiet=True))
    assert_same_dataset(reference, out)


def test_sigkill_and_resume_gives_the_same_dataset(tmp_path, catalogue, reference):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "datagen", "build", "tiny", "--out", str(out), "--catalogue", str(catalogue),
           "--quiet"]
    rng = random.Random(1)
    kills = 0
    for attempt in range(6):
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(rng.uniform(1.0, 5.0))
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            kills += 1
        else:
            break
    assert kills >= 1
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert not list(out.glob("*.partial"))
    assert verify(out) == []
    assert_same_dataset(reference, out)


def test_a_build_logs_its_progress_in_lines_when_stderr_is_no_terminal(tmp_path, catalogue, reference):
    """Redirected stderr: progress lines (done/total, rate, time left) through the log, no carriage returns."""
    out = tmp_path / "logged"
    code = ("import sys; import datagen.build.executors as e; e.PROGRESS_EVERY = 0\n"
            "from datagen.__main__ import main\n"
            f"sys.exit(main(['build', 'tiny', '--out', {str(out)!r}, '--catalogue', {str(catalogue)!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "\r" not in r.stderr
    total = sum(s["rows"] for s in shards.read_manifest(reference)["shards"])
    lines = [line for line in r.stderr.splitlines() if " build: " in line]
    assert len(lines) == -(-total // TINY_RENDER["shard_size"]) + 1, r.stderr  # one per shard, then the last
    assert all(re.search(rf"build: \d+/{total} models \(\d+%\), \S+ models/s, ETA \S+$", x) for x in lines[:-1])
    assert re.search(rf"build: done, {total}/{total} models in \S+$", lines[-1]), lines[-1]
    assert_same_dataset(reference, out)


def test_rerun_of_a_complete_build_renders_nothing(reference, catalogue):
    before = {p.name: p.stat().st_mtime_ns for p in reference.glob("shard-*.h5")}
    figures = shards.read_manifest(reference)["raycast_agreement"]
    build("tiny", reference, BuildOptions(catalogue=catalogue, quiet=True))
    after = {p.name: p.stat().st_mtime_ns for p in reference.glob("shard-*.h5")}
    assert before == after
    # the kept shards carry their ray-cast figures, so the rewritten manifest still sums them all
    assert figures["silhouette_iou"]["n"] == 7
    assert shards.read_manifest(reference)["raycast_agreement"] == figures


def test_broken_meshes_are_recorded_and_good_ones_built(tmp_path):
    root = tmp_path / "meshes"
    (root / "good").mkdir(parents=True)
    (root / "bad").mkdir(parents=True)
    meshfixtures.write_box_obj(root / "good", "box", size=0.7)
    meshfixtures.write_textured_obj(root / "good", "tex")
    (root / "bad" / "empty.obj").write_bytes(b"")
    (root / "bad" / "garbage.obj").write_bytes(os.urandom(2000))
    (root / "bad" / "nan.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    cat = write_catalogue(tmp_path / "cat.yaml", folder_root=root)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "datagen", "build", "meshes", "--out", str(out), "--catalogue",
                        str(cat), "--quiet"], capture_output=True, text=True)
    assert r.returncode == 1, r.stderr  # some models failed
    m = shards.read_manifest(out)
    failed = {f["key"]: f["reason"] for f in m["failures"]}
    assert set(failed) == {"bad/empty.obj", "bad/garbage.obj", "bad/nan.obj"}
    assert all(reason and "\n" not in reason for reason in failed.values())
    assert sum(s["rows"] for s in m["shards"]) == 2
    assert verify(out) == []
    assert "failed bad/nan.obj" in r.stdout


def test_verify_catches_byte_flips_and_truncation(tmp_path, reference):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(reference, bad)
    shard = bad / "shard-00001.h5"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    problems = verify(bad)
    assert problems and all("shard-00001.h5" in p for p in problems)
    # truncation
    s2 = bad / "shard-00002.h5"
    s2.write_bytes(s2.read_bytes()[:1000])
    problems = verify(bad)
    assert any("shard-00002.h5" in p and ("truncated" in p or "not a readable" in p) for p in problems)
    # a deleted shard
    (bad / "shard-00000.h5").unlink()
    problems = verify(bad)
    assert any("shard-00000.h5: shard file is missing" in p for p in problems)
    r = subprocess.run([sys.executable, "-m", "datagen", "verify", str(bad)], capture_output=True, text=True)
    assert r.returncode == 1 and "shard-00001.h5" in r.stdout


def test_verify_without_checksums_still_finds_corrupt_rows(tmp_path, reference):
    """A flipped byte inside compressed data is caught by the per-chunk checksums, naming the row."""
    import shutil

    import h5py

    bad = tmp_path / "rows"
    shutil.copytree(reference, bad)
    shard = bad / "shard-00000.h5"
    with h5py.File(shard, "r") as f:
        ds = f["view_depth"]  # chunks of one (row, view): chunk 8 is row 1, view 0
        offset = ds.id.get_chunk_info(ds.shape[1]).byte_offset
    data = bytearray(shard.read_bytes())
    data[offset + 10] ^= 0x55
    shard.write_bytes(bytes(data))
    problems = verify(bad, checksums=False)
    assert any("shard-00000.h5: row 1" in p and "view_depth" in p for p in problems), problems


def test_manifest_is_plain_yaml(reference):
    text = (reference / "manifest.yaml").read_text()
    assert "!!python" not in text
    data = yaml.safe_load(text)
    # the model's data is the file's, key for key and in order
    assert yaml.safe_dump(shards.read_manifest(reference).plain(), sort_keys=False, allow_unicode=True) == text
    assert list(data)[:5] == ["schema_version", "package_version", "name", "description", "complete"]
    assert data["schema_version"] == shards.SCHEMA_VERSION == 2


def test_foreign_manifest_is_refused(tmp_path):
    (tmp_path / "manifest.yaml").write_text("shards: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(shards.ShardError, match="not plain YAML"):
        shards.read_manifest(tmp_path)


def test_bad_input_corpus_with_good_meshes(tmp_path):
    """Every bad file of the corpus is recorded with a one-line reason; every good one is built."""
    root = tmp_path / "corpus"
    expected_bad = meshfixtures.write_bad_corpus(root / "bad")
    good = meshfixtures.write_good_corpus(root / "good")
    cat_path = tmp_path / "cat.yaml"
    write_catalogue(cat_path, folder_root=root)
    data = yaml.safe_load(cat_path.read_text())
    data["datasets"]["meshes"]["source"]["category"] = "mesh"
    data["datasets"]["meshes"]["categories"] = {"seen": ["mesh"]}
    cat_path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "datagen", "build", "meshes", "--out", str(out), "--catalogue",
                        str(cat_path), "--quiet"], capture_output=True, text=True)
    assert r.returncode == 1, r.stderr[-2000:]
    m = shards.read_manifest(out)
    failed = {f["key"]: f["reason"] for f in m["failures"]}
    built = sum(s["rows"] for s in m["shards"])
    listed_bad = [k for k in failed if k.startswith("bad/")]
    assert not [k for k in failed if k.startswith("good/")], failed
    assert built >= len(good)
    for reason in failed.values():
        assert reason and "\n" not in reason and len(reason) < 400
    # every file of the bad corpus that the folder source lists (mesh extensions) failed
    listable = [p for p in expected_bad if p.rsplit(".", 1)[-1].lower() in ("obj", "ply", "off", "glb", "gltf", "stl")]
    assert len(listed_bad) == len(listable), sorted(set(listable) - set(failed))
    assert verify(out) == []


def test_shapenet_fixture_builds(tmp_path):
    from tests import sourcefixtures

    root = tmp_path / "ShapeNetCore.v2"
    sourcefixtures.make_shapenet_v2(root)
    cat = tmp_path / "cat.yaml"
    data = yaml.safe_load(write_catalogue(cat).read_text())
    data["datasets"]["sn"] = {"description": "ShapeNet fixture", "source": {"type": "shapenet", "version": "auto"},
                              "categories": {"seen": ["chair", "airplane"]}, "render": dict(TINY_RENDER)}
    cat.write_text(yaml.safe_dump(data))
    out = tmp_path / "sn"
    m = build("sn", out, BuildOptions(source_root=root, catalogue=cat, quiet=True))
    assert sum(s["rows"] for s in m["shards"]) >= 2
    assert not m["failures"], m["failures"]
    assert verify(out) == []


def test_missing_materials_degraded_or_strict(tmp_path):
    """Missing MTL / textures: rendered degraded and listed (shard + manifest), or failures when strict."""
    from datagen.build import BuildError
    from datagen.sources import CatalogueError

    root = tmp_path / "corpus"
    missing = meshfixtures.write_missing_material_corpus(root / "mat")
    meshfixtures.write_box_obj(root / "good", "box")
    cat_path = write_catalogue(tmp_path / "cat.yaml", folder_root=root)
    data = yaml.safe_load(cat_path.read_text())
    entry = data["datasets"]["meshes"]
    entry["source"]["category"] = "mesh"
    entry["categories"] = {"seen": ["mesh"]}
    entry["render"]["shard_size"] = 8
    data["datasets"]["strict"] = {**entry, "strict_materials": True}
    cat_path.write_text(yaml.safe_dump(data))
    keys = {str(Path(p).relative_to(root).as_posix()): w["missing"] for p, w in missing.items()}

    out = tmp_path / "out"
    m = build("meshes", out, BuildOptions(catalogue=cat_path, quiet=True))
    assert m["failures"] == [] and sum(s["rows"] for s in m["shards"]) == 4
    assert m["config"]["strict_materials"] is False
    listed = {d["key"]: d["reason"] for d in m["degraded"]}
    assert set(listed) == set(keys)
    assert all(name in listed[k] and "\n" not in listed[k] for k, name in keys.items())
    rows = read_all(out)
    assert {k: str(r["degraded"].decode() if isinstance(r["degraded"], bytes) else r["degraded"])
            for k, r in rows.items()} == {**listed, "good/box.obj": ""}
    assert verify(out) == []
    with pytest.raises(BuildError, match="strict_materials"):
        build("meshes", out, BuildOptions(catalogue=cat_path, quiet=True, strict_materials=True))

    # the catalogue field (the CLI's --strict-materials passes strict_materials=True the same way)
    m = build("strict", tmp_path / "strict", BuildOptions(catalogue=cat_path, quiet=True))
    assert m["config"]["strict_materials"] is True and m["degraded"] == []
    failed = {f["key"]: f["reason"] for f in m["failures"]}
    assert set(failed) == set(keys) and all(name in failed[k] for k, name in keys.items())
    assert sum(s["rows"] for s in m["shards"]) == 1

    data["datasets"]["strict"]["strict_materials"] = "yes"
    cat_path.write_text(yaml.safe_dump(data))
    with pytest.raises(CatalogueError, match="strict_materials"):
        build("strict", tmp_path / "x", BuildOptions(catalogue=cat_path, quiet=True))


def test_worker_threads_share_the_cores_among_local_workers(monkeypatch):
    from datagen.build import THREADS_ENV, BuildError, available_cores, set_worker_threads, worker_threads

    monkeypatch.delenv(THREADS_ENV, raising=False)
    assert worker_threads(1, None) == available_cores()
    assert worker_threads(2, None) == max(1, available_cores() // 2)
    assert worker_threads(4096, None) == 1
    assert worker_threads(2, "tcp://host:8786") is None  # a scheduler's workers keep their pools' default
    monkeypatch.setenv(THREADS_ENV, "3")
    assert worker_threads(2, None) == 3 and worker_threads(2, "tcp://host:8786") == 3
    monkeypatch.setenv(THREADS_ENV, "zero")
    with pytest.raises(BuildError, match=f"{THREADS_ENV}='zero': expected a positive integer"):
        worker_threads(2, None)

    import drjit as dr
    import numba

    from datagen.mitsuba import select_variant

    select_variant()
    before = (dr.thread_count(), numba.get_num_threads())
    try:
        set_worker_threads(1)
        assert (dr.thread_count(), numba.get_num_threads()) == (1, 1)
    finally:
        dr.set_thread_count(before[0])
        numba.set_num_threads(before[1])


def test_the_sampler_is_part_of_the_plan():
    """A render block without a sampler meant the independent sampler before multijitter became the
    default: its plan hash changes, so a resume never mixes the two kinds of images."""
    import hashlib
    import json

    from datagen import shards
    from datagen.build.planning import _plan_hash

    old = {"views": 2, "spp": 4}
    blob = json.dumps({"render": old, "seed": 0, "keys": ["k"], "schema": 1}, sort_keys=True)
    earlier = hashlib.sha256(blob.encode()).hexdigest()[:16]  # the hash earlier versions gave this plan
    assert _plan_hash(old, 0, ["k"]) != earlier
    hashes = {_plan_hash({**old, "sampler": s}, 0, ["k"]) for s in ("independent", "multijitter", "stratified")}
    assert len(hashes) == 3
