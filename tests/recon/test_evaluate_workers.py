"""``recon evaluate`` spread over processes and a Dask cluster, and resumed after a crash: the
tables are the same to the last digit however the models are spread (one process, ``--jobs 2``,
a local Dask cluster, an external scheduler whose worker is killed in the middle), and a rerun
after ``kill -9`` scores only the models without a record."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")

from recon.commands import evaluate as evaluate_command  # noqa: E402
from recon.evaluation import records  # noqa: E402
from recon.evaluation.scoring import EvaluateOptions, evaluate  # noqa: E402
from tests.recon.test_evaluate import build_smoke, train_tiny_runs  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    return build_smoke(tmp_path_factory.mktemp("smoke"))


@pytest.fixture(scope="module")
def runs(smoke, tmp_path_factory):
    r = train_tiny_runs(smoke, tmp_path_factory.mktemp("runs"))
    return [str(r[k]) for k in ("coord", "mdcn", "mtdcn")]


#: one batch per model pair, every model of the build
OPTIONS = dict(split="all", batch_size=2, progress=False)


@pytest.fixture(scope="module")
def single(smoke, runs, tmp_path_factory):
    """The reference: one process."""
    out = tmp_path_factory.mktemp("single")
    evaluate(smoke, runs, out, EvaluateOptions(**OPTIONS))
    return out


def tables(out: Path) -> dict:
    """What must not change: metrics.csv, metrics.json but its timing, metrics.md but its time line."""
    body = json.loads((out / "metrics.json").read_text())
    body.pop("timing")
    md = [line for line in (out / "metrics.md").read_text().splitlines() if not line.startswith("- time:")]
    return {"csv": (out / "metrics.csv").read_text(), "json": body, "md": md}


def assert_same_tables(a: Path, b: Path) -> None:
    ta, tb = tables(a), tables(b)
    assert ta["csv"] == tb["csv"]
    assert ta["md"] == tb["md"]
    assert ta["json"] == tb["json"]


@pytest.mark.parametrize("backend", ["loky", "dask"])
def test_two_processes_give_the_tables_of_one(smoke, runs, single, tmp_path, backend):
    out = tmp_path / backend
    report = evaluate(smoke, runs, out, EvaluateOptions(**OPTIONS, jobs=2, backend=backend))
    assert report["timing"]["jobs"] == 2 and report["timing"]["models"] == report["n_models"] == 8
    assert report["timing"]["worker_processes"] <= 2  # kept, not restarted between batches
    assert sorted(records.RecordStore(out / records.FOLDER).done()) == list(range(8))
    assert_same_tables(single, out)


def test_a_rerun_scores_only_the_models_without_a_record(smoke, runs, single, tmp_path):
    out = tmp_path / "resumed"
    evaluate(smoke, runs, out, EvaluateOptions(**{**OPTIONS, "limit": 3}))
    store = records.RecordStore(out / records.FOLDER)
    first = {i: store.path(i).stat().st_mtime_ns for i in store.done()}
    assert sorted(first) == [0, 1, 2]
    report = evaluate(smoke, runs, out, EvaluateOptions(**OPTIONS))
    assert report["timing"]["models"] == 5  # the five without a record
    assert {i: store.path(i).stat().st_mtime_ns for i in first} == first  # not scored again
    assert_same_tables(single, out)


def test_records_of_other_settings_are_refused_in_one_line(smoke, runs, tmp_path, capsys):
    out = tmp_path / "other"
    evaluate(smoke, runs, out, EvaluateOptions(**{**OPTIONS, "limit": 1}))
    args = ["--data", str(smoke), "--runs", *runs, "--out", str(out), "--split", "all", "--batch-size", "2", "--quiet"]
    assert evaluate_command.main(args + ["--icp-iterations", "20"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out / records.FOLDER) in err[0] and "icp_iterations differ" in err[0], err
    assert evaluate_command.main(args[:3] + [runs[0]] + args[6:]) == 2  # other runs
    assert "runs differ" in capsys.readouterr().err
    assert sorted(records.RecordStore(out / records.FOLDER).done()) == [0]  # nothing lost
    assert evaluate_command.main(args + ["--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--scheduler: needs --backend dask" in capsys.readouterr().err


def _wait_for_records(folder: Path, n: int, proc=None, timeout: float = 300) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = len(list(folder.glob("[0-9]*.json")))
        if got >= n or (proc is not None and proc.poll() is not None):
            return got
        time.sleep(0.02)
    return len(list(folder.glob("[0-9]*.json")))


def test_kill_9_then_rerun_gives_the_same_tables(smoke, runs, single, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "recon", "evaluate", "--data", str(smoke), "--runs", *runs, "--out", str(out),
           "--split", "all", "--batch-size", "2", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    got = _wait_for_records(out / records.FOLDER, 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 3 <= got < 8, f"killed after {got} records"  # in the middle
    store = records.RecordStore(out / records.FOLDER)
    before = {i: store.path(i).stat().st_mtime_ns for i in store.done()}
    assert not (out / "metrics.json").exists()
    rerun = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr
    timing = json.loads((out / "metrics.json").read_text())["timing"]
    assert timing["models"] == 8 - len(before)
    assert {i: store.path(i).stat().st_mtime_ns for i in before} == before
    assert_same_tables(single, out)


def test_external_scheduler_with_a_killed_worker_gives_the_same_tables(smoke, runs, single, tmp_path):
    dask_cluster = pytest.importorskip("tests.datagen.test_dask_cluster")
    if not dask_cluster.DASK.exists():
        pytest.skip(f"{dask_cluster.DASK} (the dask command of this environment) is missing")
    from distributed import Client

    address = f"tcp://127.0.0.1:{dask_cluster._port()}"
    env = {"PYTHONPATH": str(ROOT)}
    procs = [dask_cluster._start(["scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                                  "--no-dashboard"], tmp_path / "scheduler.log", **env)]
    try:
        for i in range(2):
            procs.append(dask_cluster._start(["worker", address, "--nthreads", "1", "--no-dashboard", "--host",
                                              "127.0.0.1", "--name", f"w{i}", "--memory-limit", "0"],
                                             tmp_path / f"worker{i}.log", **env))
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
        out = tmp_path / "cluster"
        killed: dict = {}

        def kill_one_worker():  # when the first record is written, the worker w1 goes (nanny and all)
            killed["records_then"] = _wait_for_records(out / records.FOLDER, 1, timeout=120)
            os.killpg(procs[2].pid, signal.SIGKILL)
            procs[2].wait()

        watcher = threading.Thread(target=kill_one_worker, daemon=True)
        watcher.start()
        report = evaluate(smoke, runs, out, EvaluateOptions(**OPTIONS, backend="dask", scheduler=address))
        watcher.join(timeout=60)
        assert 1 <= killed.get("records_then", 0) < 8, killed  # killed in the middle
        assert report["timing"]["models"] == 8
        assert_same_tables(single, out)
    finally:
        for p in reversed(procs):
            dask_cluster._stop(p)


def test_nearest_neighbours_on_torch_give_the_cKDTree_figures(smoke, tmp_path):
    opts = dict(oracle=True, split="all", limit=2, icp_iterations=30, progress=False)
    kd = evaluate(smoke, [], tmp_path / "kd", EvaluateOptions(**opts))
    th = evaluate(smoke, [], tmp_path / "torch", EvaluateOptions(**opts, nn="cpu"))
    assert kd["settings"]["nn"] == "kdtree" and th["settings"]["nn"] == "cpu"
    assert len(kd["records"]) == len(th["records"]) > 0
    for a, b in zip(kd["records"], th["records"]):
        assert a.keys() == b.keys()
        for k, v in a.items():
            if isinstance(v, float):
                assert v == pytest.approx(b[k], abs=1e-6, nan_ok=True), (a["key"], a["method"], k)
            else:
                assert v == b[k]
