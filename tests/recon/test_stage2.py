"""recon.data.stage2_build on a fake build, with stand-in 2D-3D nets (an oracle and a noisy oracle)."""

import h5py
import numpy as np
import pytest
import torch

from datagen import shards
from common import projection
from recon.data import encoding
from recon.data import stage2_build as stage2
from recon.commands import stage2 as stage2_command
from recon.data.index import BuildIndex
from recon.data.datasets import ModelRows, make_dataset
from tests.shardfixtures import make_fake_build

RES, VIEWS = 24, 2


class Oracle(torch.nn.Module):
    """Returns the ground-truth coordinate image of the input RGB it is given (looked up)."""

    def __init__(self, folder, noise: float = 0.0):
        super().__init__()
        self.table = {}
        rows = ModelRows(folder)
        for i in range(len(rows)):
            r = rows[i]
            for v in range(r["rgb"].shape[0]):
                c = r["coord"][v].astype(np.float32) * r["coord_mask"][v][..., None]
                self.table[r["rgb"][v].tobytes()] = torch.from_numpy(c).permute(2, 0, 1)
        self.noise = noise
        self.gen = torch.Generator().manual_seed(0)

    def forward(self, x):
        rgb = encoding.decode_rgb(x).permute(0, 2, 3, 1).cpu().numpy()
        out = torch.stack([self.table[np.ascontiguousarray(im).tobytes()] for im in rgb]).to(x.device)
        if self.noise:
            out = out + self.noise * torch.randn(out.shape, generator=self.gen).to(x.device)
        return out


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    return make_fake_build(tmp_path_factory.mktemp("s2") / "b", n_models=6, views=VIEWS, res=RES)


@pytest.fixture
def nets(build, monkeypatch):
    table = {"good": Oracle(build), "bad": Oracle(build, noise=0.03)}
    monkeypatch.setattr(stage2, "load_net", lambda run, device: (table[str(run)], {"run": str(run)}))
    return table


def test_encoding_round_trip_used_by_the_oracle():
    x = torch.arange(256, dtype=torch.uint8)
    assert torch.equal(encoding.decode_rgb(encoding.encode_rgb(x)), x)


def test_stage2_oracle_writes_a_valid_folder(build, nets, tmp_path):
    out = tmp_path / "s2"
    m = stage2.make_stage2(build, "good", "good", out, stage2.Stage2Options(U=5, batch_size=3, rows_per_shard=4))
    src = BuildIndex(build)
    n_train = sum(s == "train" for s in src.splits)
    n_test = sum(s == "test" for s in src.splits)
    assert m["rows"] == {"train": n_train * VIEWS, "test": n_test}
    # valid folder: manifest on disk, checksums, attributes
    disk = shards.read_manifest(out)
    assert disk["rows"] == m["rows"] and disk["source"]["data"] == str(build.resolve())
    assert sum(s["rows"] for s in disk["shards"]) == n_train * VIEWS + n_test and len(disk["shards"]) == 3
    for s in disk["shards"]:
        assert shards.sha256_file(out / s["file"]) == s["sha256"]
        with h5py.File(out / s["file"], "r") as f:
            assert np.array_equal(f.attrs["K"], src.K) and f.attrs["U"] == 5
            assert np.array_equal(f.attrs["view_extrinsic"], src.view_extrinsic)
            # the manifest names the filters its shards were written with
            dcpl = f["part_depth"].id.get_create_plist()
            assert disk["compression"]["filter"] == "gzip" and f["part_depth"].compression == "gzip"
            assert f["part_depth"].compression_opts == disk["compression"]["level"] and dcpl.get_nfilters() == 3
    assert not list(out.glob("*.partial"))
    # every row equals the numpy projection of the masked ground-truth cloud
    s2 = ModelRows(out)
    rows = ModelRows(build)
    K, E = src.K, src.view_extrinsic
    for i in range(len(s2)):
        r = s2.read(i, ["part_depth", "part_texture", "view_depth", "view_texture", "view", "source_row"])
        g, v = int(r["source_row"]), int(r["view"])
        assert r["split"] == src.splits[g] and r["key"] == src.keys[g]
        assert v in (range(VIEWS) if r["split"] == "train" else [0])
        srow = rows.read(g)
        mask = srow["mask"][v]
        pts = srow["coord"][v].astype(np.float32)[mask]
        d_np, i_np = projection.project_points(pts, K, E, RES, RES, 5)
        assert np.array_equal(r["part_depth"], d_np)
        assert np.array_equal(r["part_texture"], projection.gather(i_np, srow["rgb"][v][mask]))
        assert np.array_equal(r["view_depth"], srow["view_depth"])
        assert np.array_equal(r["view_texture"], srow["view_texture"])
        both = (r["part_depth"] > 0) & (r["view_depth"] > 0)
        close = np.abs(r["part_depth"] - r["view_depth"])[both] < 0.03
        assert close.mean() > 0.4  # the visible part matches the ground truth
    # gap figures
    gap = m["gap"]
    f = gap["figures"]
    assert set(f) == {"train_bad", "train_good", "test_good"}
    assert f["train_bad"] == f["train_good"]  # bad == good here: no gap from the scheme
    assert f["train_bad"]["coord_l1"] == 0.0 and f["test_good"]["coord_l1"] == 0.0
    assert 0.2 < f["test_good"]["coverage"] < 1.0 and f["test_good"]["depth_mae"] > 0
    assert gap["with_scheme"] == gap["without_scheme"]
    # the completion-net datasets read it
    md = make_dataset("mdcn", out, "train")
    assert len(md) == n_train * VIEWS and md[0]["input"].shape == (8, 1, RES, RES)
    assert make_dataset("mtdcn", out, "test")[0]["target"].shape == (8, 4, RES, RES)


def test_stage2_bad_net_and_the_gap(build, nets, tmp_path):
    m = stage2.make_stage2(build, "good", "bad", tmp_path / "s2", stage2.Stage2Options(batch_size=4))
    f = m["gap"]["figures"]
    assert f["train_bad"]["coord_l1"] > 0.01 and f["train_good"]["coord_l1"] == 0.0
    assert f["train_bad"]["depth_mae"] > f["train_good"]["depth_mae"]
    assert f["train_bad"]["spurious"] > f["train_good"]["spurious"]
    w, wo = m["gap"]["with_scheme"], m["gap"]["without_scheme"]
    for k in ("depth_mae", "coverage", "spurious", "coord_l1"):
        assert w[k] == pytest.approx(f["test_good"][k] - f["train_bad"][k])
        assert wo[k] == pytest.approx(f["test_good"][k] - f["train_good"][k])
    assert m["source"]["bad_meta"] == {"run": "bad"}
    assert shards.read_manifest(tmp_path / "s2")["gap"]["figures"] == f


def test_stage2_records_a_corrupt_source_row(build, nets, tmp_path):
    import shutil

    src = tmp_path / "b"
    shutil.copytree(build, src)
    path = src / "shard-00001.h5"
    with h5py.File(path, "r") as f:
        info = f["rgb"].id.get_chunk_info_by_coord((0, 0, 0, 0, 0))
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        b = fh.read(1)
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes([b[0] ^ 0xFF]))
    bad_key = BuildIndex(src).keys[3]
    m = stage2.make_stage2(src, "good", "good", tmp_path / "s2", stage2.Stage2Options(measure_good_on_train=False))
    assert len(m["failures"]) == 1 and m["failures"][0]["key"] == bad_key
    assert "shard-00001.h5" in m["failures"][0]["reason"]
    assert bad_key not in BuildIndex(tmp_path / "s2").keys and sum(m["rows"].values()) > 0
    assert "train_good" not in m["gap"]["figures"] and m["gap"]["without_scheme"] is None


def test_stage2_cli(build, nets, tmp_path, capsys):
    out = tmp_path / "s2"
    argv = ["--data", str(build), "--good", "good", "--bad", "bad", "--out", str(out), "--device", "cpu"]
    assert stage2_command.main(argv + ["--U", "5", "--batch-size", "5"]) == 0
    assert "train_bad" in capsys.readouterr().out
    assert stage2_command.main(argv) == 2  # refuses to overwrite
    assert "already holds" in capsys.readouterr().err
    assert stage2_command.main(argv + ["--overwrite", "--eval-views", "all"]) == 0
    n_test = sum(s == "test" for s in BuildIndex(build).splits)
    assert shards.read_manifest(out)["rows"]["test"] == n_test * VIEWS


def test_stage2_with_real_runs(tmp_path):
    """End to end with recon.train: two tiny coord runs (2 steps) loaded by load_run."""
    from recon.train.config import TrainConfig
    from recon.train.loop import train
    folder = make_fake_build(tmp_path / "b", n_models=6, views=VIEWS, res=32)
    runs = {}
    for name, views in (("good", "all"), ("bad", "one")):
        cfg = TrainConfig(max_steps=2, epochs=1, decay_epochs=0, batch_size=4, views=views,
                          quiet=True, device="cpu", evaluate=False)
        runs[name] = train("coord", folder, tmp_path / name, cfg)["run"]
    m = stage2.make_stage2(folder, runs["good"], runs["bad"], tmp_path / "s2")
    n_train = sum(s == "train" for s in BuildIndex(folder).splits)
    assert m["rows"]["train"] == n_train * VIEWS
    assert set(m["gap"]["figures"]) == {"train_bad", "train_good", "test_good"}
    assert m["source"]["good_meta"]["kind"] == "coord"
    item = make_dataset("mtdcn", tmp_path / "s2", "train")[0]
    assert item["input"].shape == (8, 4, 32, 32) and torch.isfinite(item["input"]).all()
