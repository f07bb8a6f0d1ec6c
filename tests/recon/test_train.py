"""Training: presets, schedule, sampler, losses, run folder, exact resume, CLI.

The datasets here are small in-memory stand-ins with the items of
``recon.data.datasets.make_dataset`` (the real reader is tested with its own module).
"""

import csv
import json
import sys
import types

import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from common.errors import InputError
from recon.train import checkpoint as ck
from recon.train.config import TrainConfig, resolve_config
from recon.train.loop import train
from recon.train.losses import evaluate, loss_fn
from recon.train.runs import load_run
from recon.train.schedule import EpochSampler, lr_factor
from recon.commands import train as train_command


class CoordItems(Dataset):
    """Items like make_dataset("coord"): rgb (3,H,W), coord (3,H,W) 0 off-mask, mask (H,W) bool."""

    def __init__(self, n, res=16, seed=0):
        g = torch.Generator().manual_seed(seed)
        yy, xx = torch.meshgrid(torch.linspace(-1, 1, res), torch.linspace(-1, 1, res), indexing="ij")
        self.items = []
        for _ in range(n):
            c = torch.rand(2, generator=g) * 0.6 - 0.3
            r = 0.4 + 0.4 * torch.rand(1, generator=g)
            mask = (xx - c[0]) ** 2 + (yy - c[1]) ** 2 < r**2
            coord = torch.stack([xx * 0.5, yy * 0.5, (r**2 - (xx - c[0]) ** 2 - (yy - c[1]) ** 2).clamp_min(0)])
            coord = coord * mask
            rgb = torch.where(mask, torch.stack([xx, yy, -xx]), torch.full((3, res, res), -1.0))
            self.items.append({"rgb": rgb.float(), "coord": coord.float(), "mask": mask})

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


class ViewItems(Dataset):
    """Items like make_dataset("mdcn"|"mtdcn"): input / target (8, C, H, W)."""

    def __init__(self, n, channels, res=16, seed=0):
        g = torch.Generator().manual_seed(seed)
        self.items = []
        for _ in range(n):
            coarse = torch.rand(8 * channels, 1, 4, 4, generator=g) * 1.6 - 0.8
            target = torch.nn.functional.interpolate(coarse, size=(res, res), mode="bilinear",
                                                     align_corners=True).reshape(8, channels, res, res)
            keep = torch.rand(8, 1, res, res, generator=g) > 0.5
            self.items.append({"input": torch.where(keep, target, torch.full_like(target, -1.0)),
                               "target": target})

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


TINY = {"n_down": 3, "base": 4, "max_channels": 16, "dropout_inner": 1}


def _cfg(**kw):
    base = dict(net_size=TINY, epochs=2, decay_epochs=1, batch_size=4, lr=2e-3, seed=3, quiet=True,
                device="cpu")
    base.update(kw)
    return TrainConfig(**base)


def _weights(run):
    t, _ = ck.load_checkpoint(run / "model.ckpt")
    return t


@pytest.fixture(scope="module")
def coord_data():
    return {"train": CoordItems(10, seed=1), "test": CoordItems(3, seed=2)}


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_presets():
    p = resolve_config("coord", TrainConfig(preset="paper"), (256, 256))
    assert (p.lr, p.batch_size, p.epochs, p.decay_epochs, p.betas) == (0.0009, 64, 200, 100, (0.5, 0.999))
    assert p.net_size == {"n_down": 8, "base": 64, "max_channels": 512, "dropout_inner": 3}
    assert (resolve_config("mdcn", TrainConfig(preset="paper")).lr,
            resolve_config("mdcn", TrainConfig(preset="paper")).batch_size) == (0.0012, 128)
    m = resolve_config("mtdcn", TrainConfig(preset="paper"))
    assert (m.lr, m.batch_size) == (0.0008, 48)
    assert resolve_config("coord", TrainConfig(epochs=6)).decay_epochs == 3  # the preset's half
    s = resolve_config("coord", TrainConfig(), (64, 64))
    assert s.net_size["n_down"] == 6
    assert resolve_config("coord", TrainConfig(), (32, 32)).net_size["n_down"] == 5
    with pytest.raises(ValueError, match="not a positive multiple"):
        resolve_config("coord", TrainConfig(preset="paper"), (64, 64))
    with pytest.raises(ValueError, match="coord_loss"):
        resolve_config("coord", TrainConfig(coord_loss="l2"))


def test_lr_schedule():
    f = [lr_factor(e, 200, 100) for e in range(200)]
    assert f[:100] == [1.0] * 100
    assert f[100] == pytest.approx(100 / 101) and f[199] == pytest.approx(1 / 101)
    assert all(a > b for a, b in zip(f[100:], f[101:]))
    assert [lr_factor(e, 4, 0) for e in range(4)] == [1.0] * 4


def test_sampler():
    s = EpochSampler(10, seed=7)
    s.set_epoch(0)
    a = list(s)
    s.set_epoch(0)
    assert list(s) == a and sorted(a) == list(range(10))
    s.set_epoch(1)
    assert list(s) != a
    s.set_epoch(0, start=4)
    assert list(s) == a[4:] and len(s) == 6
    shards = [EpochSampler(10, 7, rank=r, world=2) for r in range(2)]
    got = []
    for sh in shards:
        sh.set_epoch(0)
        got += list(sh)
    assert sorted(got) == list(range(10))
    odd = [EpochSampler(9, 7, rank=r, world=2) for r in range(2)]
    assert [len(o) for o in odd] == [5, 5]


def test_losses_known_answer():
    pred = torch.zeros(1, 3, 2, 2)
    tgt = torch.zeros(1, 3, 2, 2)
    tgt[0, :, 0, 0] = 0.3           # object pixel, error 0.3 in each channel
    pred[0, :, 1, 1] = 0.2          # background pixel predicted 0.2
    mask = torch.zeros(1, 2, 2, dtype=torch.bool)
    mask[0, 0, 0] = True
    b = {"coord": tgt, "mask": mask}
    assert float(loss_fn("coord", pred, b, "plain")) == pytest.approx((0.9 + 0.6) / 12)
    assert float(loss_fn("coord", pred, b, "masked", 0.1)) == pytest.approx(0.3 + 0.1 * 0.6 / 9)
    v = {"target": torch.ones(1, 8, 1, 2, 2)}
    assert float(loss_fn("mdcn", torch.zeros(1, 8, 1, 2, 2), v)) == pytest.approx(1.0)


def test_mask_head_loss_known_answer():
    # 2 x 2 pixels, one object pixel (encoded depth 0.5), three empty (-1)
    tgt = torch.full((1, 8, 1, 2, 2), -1.0)
    tgt[:, :, 0, 0, 0] = 0.5
    pred = torch.zeros(1, 8, 2, 2, 2)
    pred[:, :, 0] = 0.3            # depth channel: error 0.2 on the object pixel; empty pixels do not count
    pred[:, :, 1, 0, 0] = 1.0      # mask channel: right on the object pixel, 0 (error 1) on the others
    assert float(loss_fn("mdcn", pred, {"target": tgt})) == pytest.approx(0.2 + 3 / 4)
    # mtdcn: colour channels too are counted on object pixels only
    tgt4 = torch.cat([torch.full((1, 8, 3, 2, 2), 0.25), tgt], dim=2)
    pred4 = torch.cat([torch.zeros(1, 8, 3, 2, 2), pred], dim=2)
    assert float(loss_fn("mtdcn", pred4, {"target": tgt4})) == pytest.approx((3 * 0.25 + 0.2) / 4 + 3 / 4)
    with pytest.raises(ValueError, match="does not fit"):
        loss_fn("mdcn", torch.zeros(1, 8, 3, 2, 2), {"target": tgt})


def test_mask_head_training_and_decoding(tmp_path):
    from recon.data import encoding
    from recon.inference.reconstructor import _decode
    from recon.nets import build_net

    with pytest.raises(ValueError, match="completion nets"):
        build_net("coord", n_down=3, base=4, max_channels=16, mask_head=True)
    with pytest.raises(ValueError, match="completion nets"):
        train("coord", {"train": CoordItems(2)}, tmp_path / "c", _cfg(mask_head=True))
    data = {"train": ViewItems(4, 1, seed=1)}
    for it in data["train"].items:   # empty pixels (-1) in the target, as real depth targets have
        it["target"] = torch.where(it["target"] < -0.3, torch.full_like(it["target"], -1.0), it["target"])
    train("mdcn", data, tmp_path / "m", _cfg(epochs=2, decay_epochs=1, batch_size=2, mask_head=True))
    model, meta = load_run(tmp_path / "m")
    assert meta["net"]["mask_head"] is True and model.mask_head
    y = model(torch.zeros(1, 8, 1, 16, 16))
    assert y.shape == (1, 8, 2, 16, 16)
    # decoding: validity from the mask channel, depth from the depth channel
    y = torch.zeros(1, 8, 2, 1, 3)
    y[..., 0, 0, :] = 0.5                           # z = 0.5 * 1.2 + 1.4 = 2.0
    y[..., 1, 0, :] = torch.tensor([0.5, -0.5, 0.5])
    y[..., 0, 0, 2] = -0.9                          # impossible depth: empty even where the mask says object
    z = _decode(model, y, 0)
    assert z[0, 0, 0].tolist() == pytest.approx([2.0, 0.0, 0.0])
    # a net without the head reads validity from the depth value alone
    plain = build_net("mdcn", n_down=3, base=4, max_channels=16)
    assert _decode(plain, y[:, :, :1], 0)[0, 0, 0].tolist() == pytest.approx([2.0, 2.0, 0.0])
    assert encoding.decode_with_mask(torch.tensor([0.5]), torch.tensor([0.1])).item() == pytest.approx(2.0)


def test_run_folder_and_load_run(tmp_path, coord_data):
    run = tmp_path / "run"
    res = train("coord", coord_data, run, _cfg(log_every=2))
    assert res["finished"] and res["epochs_done"] == 2 and res["step"] == 6
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["kind"] == "coord" and cfg["config"]["batch_size"] == 4 and cfg["net"] == TINY
    rows = list(csv.DictReader(open(run / "loss.csv")))
    assert [r["scope"] for r in rows] == ["step", "epoch", "step", "step", "epoch"]
    ep = [r for r in rows if r["scope"] == "epoch"]
    assert float(ep[0]["lr"]) == pytest.approx(2e-3) and float(ep[1]["lr"]) == pytest.approx(1e-3)
    assert all(float(r["test_masked_l1"]) > 0 for r in ep)
    assert (run / "checkpoints" / "last.ckpt").is_file()
    model, meta = load_run(run)
    assert not model.training and meta["kind"] == "coord" and meta["step"] == 6
    # the loaded model reproduces the evaluation logged at the end
    loader = torch.utils.data.DataLoader(coord_data["test"], batch_size=4)
    ev = evaluate("coord", model, loader, resolve_config("coord", _cfg()), torch.device("cpu"))
    assert ev["test_loss"] == pytest.approx(float(ep[-1]["test_loss"]), rel=1e-6)


@pytest.mark.parametrize("ema", [0.0, 0.6])
def test_resume_is_bit_exact(tmp_path, coord_data, ema):
    full = tmp_path / "full"
    train("coord", coord_data, full, _cfg(ema=ema))
    # 'killed' after epoch 1, then the same command again
    part = tmp_path / "part"
    r1 = train("coord", coord_data, part, _cfg(max_epochs=1, ema=ema))
    assert not r1["finished"] and r1["epochs_done"] == 1 and not (part / "model.ckpt").exists()
    r2 = train("coord", coord_data, part, _cfg(ema=ema))
    assert r2["finished"] and r2["step"] == 6
    # stopped in the middle of epoch 2 (step 5 of 6) by max_steps, then continued
    mid = tmp_path / "mid"
    r3 = train("coord", coord_data, mid, _cfg(max_steps=5, ema=ema))
    assert r3["finished"] and r3["step"] == 5
    _, m = ck.load_checkpoint(mid / "checkpoints" / "last.ckpt")
    assert (m["epoch"], m["batch"]) == (1, 2)
    train("coord", coord_data, mid, _cfg(ema=ema))
    want = _weights(full)
    for run in (part, mid):
        got = _weights(run)
        assert set(got) == set(want)
        for k in want:
            assert torch.equal(got[k], want[k]), (run.name, k)
    rows = lambda r: [(x["epoch"], x["step"], x["train_loss"]) for x in csv.DictReader(open(r / "loss.csv"))]
    assert rows(part) == rows(full) == rows(mid)
    # a different seed gives different weights (the comparison above is not vacuous)
    other = tmp_path / "other"
    train("coord", coord_data, other, _cfg(seed=4))
    assert not all(torch.equal(_weights(other)[k], want[k]) for k in want)


def test_ema_weights_are_the_moving_average(tmp_path, coord_data):
    """With --ema d, model.ckpt holds d * w1 + (1 - d) * w2 after two steps whose weights are w1, w2
    (the average does not change the path: the runs without it give w1 and w2), batch-norm
    statistics included; the test loss is the averaged net's."""
    w1 = _weights(_run(tmp_path / "w1", coord_data, _cfg(max_steps=1)))
    w2 = _weights(_run(tmp_path / "w2", coord_data, _cfg(max_steps=2)))
    d = 0.75
    avg = _weights(_run(tmp_path / "avg", coord_data, _cfg(max_steps=2, ema=d)))
    assert set(avg) == set(w2)
    floats = [k for k in w2 if w2[k].is_floating_point()]
    assert any("running_mean" in k for k in floats)
    for k in floats:
        torch.testing.assert_close(avg[k], d * w1[k] + (1 - d) * w2[k], rtol=1e-6, atol=1e-7)
    assert any(not torch.equal(avg[k], w2[k]) for k in floats)
    # the training path is the same: last.ckpt's own weights are w2
    t, _ = ck.load_checkpoint(tmp_path / "avg" / "checkpoints" / "last.ckpt")
    for k in floats:
        assert torch.equal(t[k], w2[k]), k
    # a full schedule: the epoch's test loss is that of the weights model.ckpt holds
    run = tmp_path / "full"
    res = train("coord", coord_data, run, _cfg(ema=0.5))
    model, _ = load_run(run, "cpu")
    got = evaluate("coord", model, DataLoader(coord_data["test"], batch_size=4), resolve_config("coord", _cfg()),
                   torch.device("cpu"))
    assert got["test_loss"] == pytest.approx(res["test_loss"], rel=1e-5)
    with pytest.raises(InputError, match="--ema"):
        resolve_config("coord", _cfg(ema=1.0))


def _run(out, data, cfg):
    train("coord", data, out, cfg)
    return out


def test_a_run_made_before_ema_existed_resumes(tmp_path, coord_data):
    """A run folder whose config.json has no ``ema`` (made before the option existed) was made
    without the average: it resumes as such, and is refused with one."""
    run = tmp_path / "r"
    train("coord", coord_data, run, _cfg(max_epochs=1))
    stored = json.loads((run / "config.json").read_text())
    del stored["config"]["ema"]
    (run / "config.json").write_text(json.dumps(stored))
    with pytest.raises(InputError, match="ema"):
        train("coord", coord_data, run, _cfg(ema=0.5))
    assert train("coord", coord_data, run, _cfg())["finished"]


def test_resume_refuses_other_settings(tmp_path, coord_data):
    run = tmp_path / "r"
    train("coord", coord_data, run, _cfg(max_epochs=1))
    with pytest.raises(ValueError, match="lr"):
        train("coord", coord_data, run, _cfg(lr=1e-3))
    res = train("coord", coord_data, run, _cfg(lr=1e-3, resume=False, epochs=1, decay_epochs=0))
    assert res["finished"] and res["step"] == 3
    # starting over removes the earlier run's files
    train("coord", coord_data, run, _cfg(resume=False, max_epochs=1))
    assert not (run / "model.ckpt").exists()
    assert len(list(csv.DictReader(open(run / "loss.csv")))) == 1


@pytest.mark.parametrize("kind,c", [("mdcn", 1), ("mtdcn", 4)])
def test_multiview_training_learns(tmp_path, kind, c):
    data = {"train": ViewItems(4, c, seed=1)}
    res = train(kind, data, tmp_path / kind, _cfg(epochs=20, decay_epochs=5, batch_size=2, lr=5e-3,
                                                     net_size=dict(TINY, dropout_inner=0)))
    rows = [r for r in csv.DictReader(open(tmp_path / kind / "loss.csv")) if r["scope"] == "epoch"]
    assert float(rows[-1]["train_loss"]) < 0.6 * float(rows[0]["train_loss"])
    model, meta = load_run(tmp_path / kind)
    assert meta["net"]["views"] == 8
    assert model(torch.zeros(1, 8, c, 16, 16)).shape == (1, 8, c, 16, 16)
    assert res["finished"]


def test_cli(tmp_path, monkeypatch, coord_data):
    calls = []

    def make_dataset(kind, folder, split, views, seed, encoded=True):
        calls.append((kind, split, views, seed, encoded))
        if split == "test":
            raise ValueError("no test split")
        return coord_data["train"]

    monkeypatch.setitem(sys.modules, "recon.data.datasets", types.SimpleNamespace(make_dataset=make_dataset))
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "manifest.yaml").write_text("schema_version: 1\n")
    run = tmp_path / "cli"
    rc = train_command.main(["coord", "--data", str(tmp_path / "data"), "--out", str(run), "--epochs", "1",
                  "--decay-epochs", "0", "--batch-size", "5", "--n-down", "2", "--base", "4",
                  "--views", "one", "--seed", "9", "--device", "cpu", "--quiet"])
    assert rc == 0
    assert calls == [("coord", "train", "one", 9, False), ("coord", "test", "one", 9, False)]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["data_manifest_sha256"] and cfg["net"]["n_down"] == 2 and cfg["config"]["views"] == "one"
    model, meta = load_run(run)
    assert meta["step"] == 2
    assert train_command.main(["coord", "--data", str(tmp_path / "missing"), "--out", str(run), "--quiet"]) == 2


def test_load_run_refuses_foreign(tmp_path):
    (tmp_path / "model.ckpt").write_bytes(b"\x80\x04junk")
    with pytest.raises(ck.CheckpointError, match="magic"):
        load_run(tmp_path)


def test_progress_bar_path(tmp_path, monkeypatch, coord_data, capsys):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    res = train("coord", coord_data, tmp_path / "bar", _cfg(quiet=False, epochs=1, decay_epochs=0))
    assert res["finished"]
    assert "coord epoch 1/1" in capsys.readouterr().err


def test_held_out_loss_on_the_eval_split(tmp_path):
    """``eval_split="val"``: loss.csv's test_loss is the val split's (a split settings may be chosen on)."""
    from tests.shardfixtures import make_fake_build

    data = make_fake_build(tmp_path / "data", n_models=6, views=1, res=32,
                           splits=["train", "train", "val", "test", "train", "val"])
    losses = {}
    for split in ("val", "test"):
        res = train("coord", data, tmp_path / split, _cfg(epochs=1, eval_split=split))
        model, _ = load_run(tmp_path / split)
        from recon.data.datasets import make_dataset

        loader = torch.utils.data.DataLoader(make_dataset("coord", data, split, "all", 3), batch_size=4)
        ev = evaluate("coord", model, loader, resolve_config("coord", _cfg()), torch.device("cpu"))
        assert res["test_loss"] == pytest.approx(ev["test_loss"], rel=1e-6)
        losses[split] = res["test_loss"]
    assert losses["val"] != losses["test"]
