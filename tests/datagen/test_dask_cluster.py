"""A build on an external Dask cluster: a ``dask scheduler`` and two ``dask worker`` processes
(local ports), one worker killed with SIGKILL (its nanny and worker process both) in the middle
of the build; the dataset equals the local build's, arrays and attributes, and the surviving
worker was recycled between batches of shards (its process id changed)."""

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from datagen import shards
from datagen.build import BuildError, build
from datagen.settings import BuildOptions
from tests.datagen.test_build import assert_same_dataset

distributed = pytest.importorskip("distributed")
DASK = Path(sys.executable).with_name("dask")


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(args, log: Path, **env) -> subprocess.Popen:
    return subprocess.Popen([str(DASK), *args], stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            start_new_session=True, env={**os.environ, "OMP_NUM_THREADS": "1", **env})


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.mark.skipif(not DASK.exists(), reason=f"{DASK} (the dask command of this environment) is missing")
def test_external_cluster_with_a_killed_worker_gives_the_local_dataset(tmp_path, catalogue, reference):
    from distributed import Client

    address = f"tcp://127.0.0.1:{_port()}"
    procs = [_start(["scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
                    tmp_path / "scheduler.log")]
    try:
        for i in range(2):
            procs.append(_start(["worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                                 "--name", f"w{i}", "--memory-limit", "0"], tmp_path / f"worker{i}.log"))
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
            before = client.run(os.getpid)
        out = tmp_path / "dask"
        planned = len(shards.read_manifest(reference)["shards"])
        killed: dict = {}

        def kill_one_worker():  # when the first shard is published, the worker w1 goes (nanny and all)
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not list(out.glob("shard-*.h5")):
                time.sleep(0.02)
            killed["shards_then"] = len(list(out.glob("shard-*.h5")))
            os.killpg(procs[2].pid, signal.SIGKILL)
            procs[2].wait()

        watcher = threading.Thread(target=kill_one_worker, daemon=True)
        watcher.start()
        m = build("tiny", out, BuildOptions(catalogue=catalogue, backend="dask", scheduler=address, quiet=True, recycle=1))
        watcher.join(timeout=60)
        assert 1 <= killed.get("shards_then", 0) < planned, killed  # killed in the middle of the build
        assert m["complete"] and m["compression"] == shards.COMPRESSION
        assert_same_dataset(reference, out)
        with Client(address, timeout=60) as client:
            after = client.run(os.getpid)
            rendered = client.run(lambda: "datagen.render" in sys.modules)
        assert all(rendered.values()), rendered  # the shards were rendered on the workers, not here
        assert len(after) == 1  # the killed worker stays gone
        assert not set(after.values()) & set(before.values())  # the survivor was restarted (recycled)
    finally:
        for p in reversed(procs):
            _stop(p)


@pytest.mark.skipif(not DASK.exists(), reason=f"{DASK} (the dask command of this environment) is missing")
def test_a_worker_that_cannot_import_the_package_stops_the_build_in_one_line(tmp_path, catalogue):
    """A worker whose Python finds another ``datagen`` (here one that fails to import) could never
    unpickle a task: the build names it before sending any, instead of waiting for ever."""
    shadow = tmp_path / "shadow" / "datagen"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('not the datagen of the build')\n")
    address = f"tcp://127.0.0.1:{_port()}"
    procs = [_start(["scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
                    tmp_path / "scheduler.log")]
    try:
        procs.append(_start(["worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                             "--name", "elsewhere"], tmp_path / "worker.log", PYTHONPATH=str(shadow.parent)))
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=60)
        t = time.monotonic()
        with pytest.raises(BuildError, match=r"Dask worker tcp://127\.0\.0\.1:\d+ cannot import datagen "
                                             r"\(ImportError: not the datagen of the build\)"):
            build("tiny", tmp_path / "out", BuildOptions(catalogue=catalogue, backend="dask", scheduler=address, quiet=True))
        assert time.monotonic() - t < 60
        assert not list((tmp_path / "out").glob("shard-*.h5"))
    finally:
        for p in reversed(procs):
            _stop(p)


@pytest.mark.skipif(not DASK.exists(), reason=f"{DASK} (the dask command of this environment) is missing")
def test_a_cluster_without_workers_stops_the_build_in_one_line(tmp_path, catalogue, monkeypatch):
    import common.workers as build_module

    monkeypatch.setattr(build_module, "WORKER_WAIT", 2)
    address = f"tcp://127.0.0.1:{_port()}"
    procs = [_start(["scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
                    tmp_path / "scheduler.log")]
    try:
        from distributed import Client

        with Client(address, timeout=60):
            pass  # the scheduler is up
        with pytest.raises(BuildError, match=r"no Dask worker joined tcp://127\.0\.0\.1:\d+ within 2 s"):
            build("tiny", tmp_path / "out", BuildOptions(catalogue=catalogue, backend="dask", scheduler=address, quiet=True))
    finally:
        for p in reversed(procs):
            _stop(p)
