"""Checkpoint format: exact round trips, and refusal (without running code) of foreign,
truncated and tampered files."""

import json
import os
import pickle
import random

import numpy as np
import pytest
import safetensors.torch
import torch
from safetensors import safe_open

from recon.train import checkpoint as ck
from recon.nets import build_net


def _all_dtypes():
    g = torch.Generator().manual_seed(0)
    return {
        "f32": torch.randn(3, 4, generator=g),
        "f64": torch.randn(5, generator=g, dtype=torch.float64),
        "f16": torch.randn(2, 2, generator=g).half(),
        "bf16": torch.randn(7, generator=g).bfloat16(),
        "i64": torch.tensor([-(2**62), 0, 2**62 + 5]),
        "i32": torch.arange(-3, 3, dtype=torch.int32),
        "i16": torch.tensor([-7, 7], dtype=torch.int16),
        "i8": torch.tensor([-128, 127], dtype=torch.int8),
        "u8": torch.arange(256, dtype=torch.uint8),
        "bool": torch.tensor([[True, False], [False, True]]),
        "scalar": torch.tensor(3.25),
        "empty": torch.zeros(0, 3),
        "noncontig": torch.arange(12.0).reshape(3, 4).t(),
        "special": torch.tensor([float("nan"), float("inf"), -float("inf"), -0.0]),
    }


def test_round_trip_all_dtypes(tmp_path):
    ts = _all_dtypes()
    meta = {"kind": "coord", "betas": (0.5, 0.999), "nested": {"a": [1, 2.5, None, True]}, "s": "é"}
    p = ck.save_checkpoint(tmp_path / "a.ckpt", ts, meta)
    got, m = ck.load_checkpoint(p)
    assert m == meta and isinstance(m["betas"], tuple)
    assert set(got) == set(ts)
    for k, t in ts.items():
        assert got[k].dtype == t.dtype and got[k].shape == t.shape, k
        # bitwise equality (nan and -0.0 included)
        assert torch.equal(got[k].reshape(-1).view(torch.uint8) if t.numel() else got[k],
                           t.contiguous().reshape(-1).view(torch.uint8) if t.numel() else t), k
    assert [f.name for f in tmp_path.iterdir()] == ["a.ckpt"]  # no temporary left


def _header(raw: bytes) -> tuple[int, dict]:
    hlen = int.from_bytes(raw[:8], "little")
    return hlen, json.loads(raw[8:8 + hlen])


def test_layout_is_safetensors(tmp_path):
    meta = {"epoch": 2, "betas": (0.5, 0.999)}
    p = ck.save_checkpoint(tmp_path / "b.ckpt", {"x": torch.arange(4, dtype=torch.int32),
                                                 "y": torch.ones(2, 3, dtype=torch.bfloat16)}, meta)
    raw = p.read_bytes()
    hlen, header = _header(raw)
    assert (header["x"]["dtype"], header["x"]["shape"]) == ("I32", [4])
    a, b = header["x"]["data_offsets"]
    assert b - a == 16 and 8 + hlen + max(e["data_offsets"][1] for k, e in header.items() if k != "__metadata__") \
        == len(raw)
    assert raw[8 + hlen + a:8 + hlen + b] == np.arange(4, dtype="<i4").tobytes()
    info = header["__metadata__"]
    assert info["format"] == ck.FORMAT
    assert len(info["sha256"]) == 64 and int(info["sha256"], 16) >= 0
    # any safetensors reader sees the tensors and our meta
    with safe_open(p, framework="pt") as f:
        assert sorted(f.keys()) == ["x", "y"]
        assert torch.equal(f.get_tensor("y"), torch.ones(2, 3, dtype=torch.bfloat16))
        assert json.loads(f.metadata()["meta"]) == {"epoch": 2, "betas": {"__tuple__": [0.5, 0.999]}}
    assert safetensors.torch.load_file(p)["x"].tolist() == [0, 1, 2, 3]


def test_shared_storage_is_saved_as_copies(tmp_path):
    base = torch.arange(6.0)
    ts = {"a": base, "b": base.view(2, 3), "c": base[3:]}
    got, _ = ck.load_checkpoint(ck.save_checkpoint(tmp_path / "s.ckpt", ts, {}))
    assert all(torch.equal(got[k], ts[k]) for k in ts)


def test_old_format_is_refused_with_advice(tmp_path):
    old = tmp_path / "last.ckpt"
    old.write_bytes(b"DPCCKPT1" + (10).to_bytes(8, "little") + b'{"format":1}' + b"\0" * 32)
    with pytest.raises(ck.CheckpointError, match=r"last\.ckpt: a checkpoint of the first densepc format.*train"):
        ck.load_checkpoint(old)


def test_foreign_safetensors_file_is_refused(tmp_path):
    p = tmp_path / "other.safetensors"
    safetensors.torch.save_file({"w": torch.zeros(3)}, p, metadata={"format": "pt"})
    with pytest.raises(ck.CheckpointError, match="other.safetensors: not a checkpoint of this format.*'pt'"):
        ck.load_checkpoint(p)
    safetensors.torch.save_file({"w": torch.zeros(3)}, p)
    with pytest.raises(ck.CheckpointError, match="other.safetensors: bad header"):
        ck.load_checkpoint(p)


def test_model_round_trip_reproduces_outputs(tmp_path):
    torch.manual_seed(0)
    net = build_net("mtdcn", n_down=3, base=8, max_channels=32, dropout_inner=1)
    net.train()
    net(torch.randn(2, 8, 4, 16, 16))  # move BN running stats away from their init
    net.eval()
    p = ck.save_checkpoint(tmp_path / "m.ckpt", ck.state_dict_to_tensors(net.state_dict()), {"kind": "mtdcn"})
    tensors, _ = ck.load_checkpoint(p)
    torch.manual_seed(123)
    net2 = build_net("mtdcn", n_down=3, base=8, max_channels=32, dropout_inner=1)
    net2.load_state_dict(ck.tensors_to_state_dict(tensors))
    net2.eval()
    x = torch.randn(1, 8, 4, 16, 16)
    with torch.no_grad():
        assert torch.equal(net(x), net2(x))


def test_optimizer_round_trip_continues_exactly(tmp_path):
    def make():
        torch.manual_seed(0)
        net = build_net("coord", n_down=2, base=4, max_channels=8, dropout_inner=0)
        opt = torch.optim.Adam(net.parameters(), lr=1e-3, betas=(0.5, 0.999))
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda e: 1.0 / (e + 1))
        return net, opt, sched

    x = torch.randn(2, 3, 8, 8)

    def step(net, opt):
        loss = net(x).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    net, opt, sched = make()
    for _ in range(3):
        step(net, opt)
        sched.step()
    opt_t, opt_m = ck.optimizer_to_tensors(opt.state_dict())
    p = ck.save_checkpoint(tmp_path / "o.ckpt", {**ck.state_dict_to_tensors(net.state_dict()), **opt_t},
                           {"optimizer": opt_m, "scheduler": ck.scheduler_state(sched)})
    tensors, meta = ck.load_checkpoint(p)
    net2, opt2, sched2 = make()
    net2.load_state_dict(ck.tensors_to_state_dict(tensors))
    opt2.load_state_dict(ck.tensors_to_optimizer(tensors, meta["optimizer"]))
    sched2.load_state_dict(meta["scheduler"])
    assert opt2.param_groups[0]["betas"] == (0.5, 0.999)
    assert opt2.param_groups[0]["lr"] == opt.param_groups[0]["lr"]
    for _ in range(2):
        step(net, opt)
        sched.step()
        step(net2, opt2)
        sched2.step()
    for a, b in zip(net.state_dict().values(), net2.state_dict().values()):
        assert torch.equal(a, b)


def test_rng_round_trip(tmp_path):
    torch.manual_seed(5)
    np.random.seed(5)
    random.seed(5)
    np.random.randn()  # leaves a cached gaussian in numpy's state
    t, m = ck.rng_state()
    p = ck.save_checkpoint(tmp_path / "r.ckpt", t, {"rng": m})
    want = (torch.rand(4), np.random.randn(3), random.random(), random.gauss(0, 1))
    torch.rand(10)
    np.random.rand(10)
    random.random()
    tensors, meta = ck.load_checkpoint(p)
    ck.set_rng_state(tensors, meta["rng"])
    got = (torch.rand(4), np.random.randn(3), random.random(), random.gauss(0, 1))
    assert torch.equal(want[0], got[0])
    assert np.array_equal(want[1], got[1])
    assert want[2:] == got[2:]


class _Marker:
    """Unpickling this object creates a file: proof that code ran."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_pickle_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.ckpt"
    evil.write_bytes(pickle.dumps({"model": _Marker(str(marker))}))
    with pytest.raises(ck.CheckpointError, match=r"evil\.ckpt: not a checkpoint of this format.*pickle"):
        ck.load_checkpoint(evil)
    assert not marker.exists()
    # the same payload behind our magic bytes is still never unpickled
    evil2 = tmp_path / "evil2.ckpt"
    payload = pickle.dumps(_Marker(str(marker)))
    evil2.write_bytes(len(payload).to_bytes(8, "little") + payload + b"\0" * 32)
    with pytest.raises(ck.CheckpointError, match="bad header"):
        ck.load_checkpoint(evil2)
    assert not marker.exists()
    # a real torch.save file
    ts = tmp_path / "torch.pt"
    torch.save({"w": torch.zeros(2)}, ts)
    with pytest.raises(ck.CheckpointError, match="not a checkpoint of this format"):
        ck.load_checkpoint(ts)


def test_foreign_and_missing(tmp_path):
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(os.urandom(1000))
    with pytest.raises(ck.CheckpointError, match="junk.ckpt"):
        ck.load_checkpoint(junk)
    empty = tmp_path / "empty.ckpt"
    empty.write_bytes(b"")
    with pytest.raises(ck.CheckpointError, match="truncated"):
        ck.load_checkpoint(empty)
    with pytest.raises(ck.CheckpointError, match="cannot read"):
        ck.load_checkpoint(tmp_path / "nope.ckpt")


def test_truncated(tmp_path):
    p = ck.save_checkpoint(tmp_path / "t.ckpt", {"w": torch.randn(100)}, {"epoch": 3})
    raw = p.read_bytes()
    hlen = int.from_bytes(raw[:8], "little")
    for cut in (3, 7, 8, 12, 8 + hlen // 2, 8 + hlen, 8 + hlen + 5, len(raw) - 1):
        q = tmp_path / f"cut{cut}.ckpt"
        q.write_bytes(raw[:cut])
        with pytest.raises(ck.CheckpointError, match=rf"cut{cut}\.ckpt.*(truncated|bad header)"):
            ck.load_checkpoint(q)
    q = tmp_path / "long.ckpt"
    q.write_bytes(raw + b"x")
    with pytest.raises(ck.CheckpointError, match="trailing"):
        ck.load_checkpoint(q)


def test_tampered(tmp_path):
    p = ck.save_checkpoint(tmp_path / "x.ckpt", {"w": torch.zeros(64), "v": torch.ones(64)}, {"epoch": 3})
    raw = bytes(p.read_bytes())
    hlen, header = _header(raw)
    for pos in (8 + hlen + 10, len(raw) - 1):
        bad = bytearray(raw)
        bad[pos] ^= 0x01
        q = tmp_path / f"data{pos}.ckpt"
        q.write_bytes(bytes(bad))
        with pytest.raises(ck.CheckpointError, match=rf"data{pos}\.ckpt: checksum mismatch"):
            ck.load_checkpoint(q)

    def rewrite(name, edit):
        text = raw[8:8 + hlen].decode()
        new = edit(text)
        assert new != text and len(new) == len(text)  # the same length: only the digest can tell
        q = tmp_path / name
        q.write_bytes(raw[:8] + new.encode() + raw[8 + hlen:])
        with pytest.raises(ck.CheckpointError, match="checksum mismatch"):
            ck.load_checkpoint(q)

    # an edited meta value; a changed dtype; the two tensors' data swapped
    rewrite("meta.ckpt", lambda t: t.replace('\\"epoch\\":3', '\\"epoch\\":9'))
    rewrite("dtype.ckpt", lambda t: t.replace('"F32"', '"I32"', 1))
    (a0, a1), (b0, b1) = header["v"]["data_offsets"], header["w"]["data_offsets"]
    rewrite("swap.ckpt", lambda t: t.replace(f"[{a0},{a1}]", "[A]").replace(f"[{b0},{b1}]", f"[{a0},{a1}]")
            .replace("[A]", f"[{b0},{b1}]"))
    # a digest of the right shape but for other content
    rewrite("digest.ckpt", lambda t: t.replace(header["__metadata__"]["sha256"], "0" * 64))


def test_bad_inputs_to_save(tmp_path):
    with pytest.raises(TypeError, match="not a tensor"):
        ck.save_checkpoint(tmp_path / "a.ckpt", {"w": np.zeros(3)}, {})
    with pytest.raises(TypeError, match="plain JSON"):
        ck.save_checkpoint(tmp_path / "a.ckpt", {}, {"obj": object()})
    with pytest.raises(TypeError, match="unsupported dtype"):
        ck.save_checkpoint(tmp_path / "a.ckpt", {"c": torch.zeros(2, dtype=torch.complex64)}, {})
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("start", [b"\x80", b"PK"])
def test_a_header_length_that_starts_like_a_pickle_or_zip_loads(tmp_path, start):
    """A checkpoint's first bytes are its header length: 0x80 there (a pickle's first byte) or
    'PK' (a zip's, a header of 19,280 bytes) is a checkpoint like any other, not a torch.save file."""
    path = tmp_path / "m.ckpt"
    t = {"w": torch.arange(6, dtype=torch.float32)}
    ck.save_checkpoint(path, t, {"note": ""})
    base = int.from_bytes(path.read_bytes()[:8], "little")
    want = int.from_bytes(start, "little")
    target = want if want > base else base + (want - base) % 256
    for pad in range(target - base - 8, target - base + 8):  # the header is padded to 8 bytes
        ck.save_checkpoint(path, t, {"note": "x" * pad})
        if path.read_bytes().startswith(start):
            break
    else:
        pytest.fail(f"no padding gave a header length starting with {start!r}")
    got, meta = ck.load_checkpoint(path)
    assert torch.equal(got["w"], t["w"]) and meta["note"] == "x" * pad
