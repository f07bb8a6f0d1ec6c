"""DistributedDataParallel training on CPU (gloo), launched as torchrun does (one process per
rank, ``RANK`` / ``WORLD_SIZE`` / ``MASTER_*`` in the environment), over a small built
dataset read through the shard reader:

* 2 ranks end with the weights of 1 process with the same global batch (float tolerance;
  nets without dropout, whose masks each rank draws from its own stream);
* a 2-rank run killed (SIGKILL, both ranks) after a mid-epoch checkpoint and started again
  ends with the weights of an uninterrupted 2-rank run (with dropout: every rank's RNG
  stream is restored);
* only rank 0 writes: rank 1 opens no file of the run folder for writing, nor renames or
  removes one (a Python audit hook in rank 1 records it).

Marked slow (five launches of two ranks: about a minute on 2 cores); ``.ci/run`` runs it.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from recon.train import checkpoint as ck
from recon.nets import build_net
from recon.train.config import TrainConfig, net_spec, resolve_config
from recon.train.loop import train
from tests.shardfixtures import make_fake_build

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]

SIZE = {"n_down": 3, "base": 4, "max_channels": 16}
CONFIG = dict(epochs=2, decay_epochs=1, batch_size=4, lr=2e-3, seed=5, quiet=True, device="cpu", threads=1,
              evaluate=False)

CHILD = r"""
import json, os, sys
spec = json.loads(sys.argv[1])
if os.environ["RANK"] != "0":  # record every write-like file operation of this rank under the run folder
    out = os.path.realpath(spec["out"])
    seen = []
    def hook(event, args):
        if event == "open" and isinstance(args[0], (str, bytes, os.PathLike)):
            mode, flags = args[1] or "", args[2] or 0
            writing = any(c in str(mode) for c in "wax+") or flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)
            path = os.path.realpath(os.fsdecode(args[0]))
        elif event in ("os.rename", "os.replace", "os.remove", "os.mkdir", "os.link"):
            writing, path = True, os.path.realpath(os.fsdecode(args[0]))
        else:
            return
        if writing and (path == out or path.startswith(out + os.sep)):
            seen.append(f"{event} {path}")
    sys.addaudithook(hook)
from recon.nets import build_net
from recon.train.config import TrainConfig, net_spec, resolve_config
from recon.train.loop import train
cfg = TrainConfig(**spec["config"])
train("coord", spec["data"], spec["out"], cfg)
if os.environ["RANK"] != "0":
    with open(spec["audit"], "w") as f:
        json.dump(seen, f)
"""


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(data, out, config: dict, tmp: Path, world: int = 2) -> list[subprocess.Popen]:
    port = _port()
    procs = []
    for rank in range(world):
        env = {**os.environ, "RANK": str(rank), "LOCAL_RANK": str(rank), "WORLD_SIZE": str(world),
               "LOCAL_WORLD_SIZE": str(world), "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port),
               "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
        spec = {"data": str(data), "out": str(out), "config": config, "audit": str(tmp / f"audit-{out.name}-{rank}.json")}
        procs.append(subprocess.Popen([sys.executable, "-c", CHILD, json.dumps(spec)], cwd=ROOT, env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    return procs


def _wait(procs, timeout=120) -> None:
    for p in procs:
        out, _ = p.communicate(timeout=timeout)
        assert p.returncode == 0, out[-2000:]


def _weights(run: Path) -> dict:
    return ck.load_checkpoint(run / "model.ckpt")[0]


def _data(tmp_path):
    # 12 models x 2 views, 8 train models = 16 items: 4 global batches of 4 per epoch
    return make_fake_build(tmp_path / "data", n_models=12, views=2, res=32,
                           splits=["train"] * 8 + ["test"] * 4)


def test_ddp_equals_one_process_and_only_rank0_writes(tmp_path):
    data = _data(tmp_path)
    config = {**CONFIG, "net_size": {**SIZE, "dropout_inner": 0}}
    one = tmp_path / "one"
    train("coord", data, one, TrainConfig(**config))
    two = tmp_path / "two"
    _wait(_launch(data, two, config, tmp_path))
    a, b = _weights(one), _weights(two)
    assert set(a) == set(b) and any("running_var" in k for k in a)  # batch norm is part of the check
    for k in a:
        torch.testing.assert_close(b[k], a[k], rtol=1e-4, atol=1e-5, msg=k)
    # the comparison is not vacuous: training moved the weights by far more than the tolerance
    init = build_net("coord", **net_spec("coord", resolve_config("coord", TrainConfig(**config),
                                                                           (32, 32)), None))
    moved = max(float((a[k] - v).abs().max()) for k, v in ck.state_dict_to_tensors(init.state_dict(), "model.").items()
                if k in a and v.is_floating_point())
    assert moved > 1e-2
    assert json.loads((tmp_path / "audit-two-1.json").read_text()) == []


def test_ddp_killed_and_resumed_ends_as_uninterrupted(tmp_path):
    data = _data(tmp_path)
    # 2 epochs of 4 steps; last.ckpt every 2 steps: mid-epoch at steps 2 and 6
    config = {**CONFIG, "net_size": {**SIZE, "dropout_inner": 1}, "save_every": 2}
    full = tmp_path / "full"
    _wait(_launch(data, full, config, tmp_path))
    part = tmp_path / "part"
    procs = _launch(data, part, config, tmp_path)
    last = part / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 120
    step = 0
    while time.monotonic() < deadline and all(p.poll() is None for p in procs):
        if last.exists():
            try:
                m = ck.load_checkpoint(last)[1]
            except ck.CheckpointError:
                m = {}
            step = int(m.get("step", 0))
            if step >= 2 and m.get("batch"):  # a mid-epoch checkpoint
                break
        time.sleep(0.005)
    for p in procs:
        p.send_signal(signal.SIGKILL)
        p.communicate()
    assert 2 <= step < 8 and not (part / "model.ckpt").exists(), f"not killed mid-run (step {step})"
    _wait(_launch(data, part, config, tmp_path))
    a, b = _weights(full), _weights(part)
    assert set(a) == set(b)
    for k in a:
        assert torch.equal(a[k], b[k]), k
