"""recon.data (index, datasets, items): index mapping, split filter, items, DataLoader workers, corrupt shards."""

import pickle

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from datagen import shards
from datagen.shards import ShardError
from recon.data import encoding
from recon.data.index import BuildIndex, ShardReader
from recon.data.datasets import ModelRows, make_dataset
from tests.shardfixtures import make_fake_build


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    return make_fake_build(tmp_path_factory.mktemp("build") / "b", n_models=7, views=3, res=16)


def _raw(folder, file, row, name):
    with h5py.File(folder / file, "r") as f:
        v = f[name][row]
    return v.decode() if isinstance(v, bytes) else v


def test_index_maps_global_rows_across_shards(build):
    ix = BuildIndex(build)
    assert ix.files == ["shard-00000.h5", "shard-00001.h5"] and ix.rows == [4, 3]
    assert len(ix) == 7 and list(ix.offsets) == [0, 4, 7]
    expected = [("shard-00000.h5", r) for r in range(4)] + [("shard-00001.h5", r) for r in range(3)]
    assert [ix.locate(i) for i in range(7)] == expected
    assert ix.locate(-1) == ("shard-00001.h5", 2)
    for i in range(7):
        file, row = ix.locate(i)
        assert _raw(build, file, row, "key") == ix.keys[i] == f"{ix.categories[i]}/m0-{i}"
    with pytest.raises(IndexError, match="out of range"):
        ix.locate(7)
    assert ix.errors == {}
    assert ix.K.shape == (3, 3) and ix.view_extrinsic.shape == (8, 4, 4)
    assert ix.column_shape("rgb") == (3, 16, 16, 3)


def test_split_filter(tmp_path):
    splits = ["train", "val", "test", "train", "train", "val"]
    folder = make_fake_build(tmp_path / "b", n_models=6, views=2, res=16, splits=splits)
    ix = BuildIndex(folder)
    assert list(ix.select("train")) == [0, 3, 4]
    assert list(ix.select("val")) == [1, 5]
    assert list(ix.select(["val", "test"])) == [1, 2, 5]
    assert list(ix.select(None)) == list(range(6)) == list(ix.select("all"))
    ds = make_dataset("gt_views", folder, "val")
    assert [ds[i]["key"] for i in range(len(ds))] == [ix.keys[1], ix.keys[5]]
    assert len(ModelRows(folder, "test")) == 1 and ModelRows(folder, "test")[0]["split"] == "test"


def test_views_all_one_random_counts(build):
    n_train = sum(s == "train" for s in BuildIndex(build).splits)
    all_ = make_dataset("coord", build, "train", views="all")
    one = make_dataset("coord", build, "train", views="one")
    assert len(all_) == 3 * n_train and len(one) == n_train
    assert [one[i]["view"] for i in range(len(one))] == [0] * n_train
    assert [all_[i]["view"] for i in range(6)] == [0, 1, 2, 0, 1, 2]
    r1 = make_dataset("coord", build, "train", views="random", seed=3)
    r2 = make_dataset("coord", build, "train", views="random", seed=3)
    assert len(r1) == n_train and np.array_equal(r1.items, r2.items)
    assert len(make_dataset("coord", build, "train", views=2)) == n_train
    with pytest.raises(ValueError, match="views must be"):
        make_dataset("coord", build, "train", views="some")


def test_coord_item_content(build):
    ds = make_dataset("coord", build, "train", views="all")
    item = ds[4]  # model 1, view 1
    g = int(ds.items[4][0])
    file, row = ds.index.locate(g)
    rgb = _raw(build, file, row, "rgb")[1]
    coord = _raw(build, file, row, "coord")[1].astype(np.float32)
    cmask = _raw(build, file, row, "coord_mask")[1]
    assert item["view"] == 1 and item["key"] == ds.index.keys[g]
    assert item["rgb"].shape == (3, 16, 16) and item["rgb"].dtype == torch.float32
    assert torch.equal(item["rgb"], encoding.encode_rgb(torch.from_numpy(rgb).permute(2, 0, 1)))
    assert item["coord"].dtype == torch.float32 and item["mask"].dtype == torch.bool
    assert np.array_equal(item["mask"].numpy(), cmask) and cmask.any()
    np.testing.assert_array_equal(item["coord"].permute(1, 2, 0).numpy()[cmask], coord[cmask])
    assert (item["coord"].permute(1, 2, 0)[~torch.from_numpy(cmask)] == 0).all()


def test_gt_views_and_model_rows(build):
    ds = make_dataset("gt_views", build, "test")
    item = ds[0]
    g = int(ds.rows[0])
    file, row = ds.index.locate(g)
    assert np.array_equal(item["depth"].numpy(), _raw(build, file, row, "view_depth"))
    assert item["texture"].shape == (8, 16, 16, 3) and item["texture"].dtype == torch.uint8
    assert item["points"].shape[1] == 6 and item["category"] == ds.index.categories[g]
    rows = ModelRows(build, "test")
    r = rows[0]
    for name in ("rgb", "mask", "coord", "coord_mask", "in_extrinsic", "view_depth", "view_texture", "points"):
        assert np.array_equal(r[name], _raw(build, file, row, name)), name
    assert r["key"] == ds.index.keys[g] and r["split"] == "test" and r["row"] == g
    assert rows.n_views == 3


def _collect(loader):
    out = []
    for batch in loader:
        for j in range(len(batch["key"])):
            out.append({k: (v[j] if not isinstance(v, list) else v[j]) for k, v in batch.items()})
    return out


def test_dataloader_workers_match_single_process(build):
    ds = make_dataset("coord", build, None, views="all")
    ds[0]  # open a handle in the parent before the workers fork
    a = _collect(DataLoader(ds, batch_size=4, num_workers=0))
    b = _collect(DataLoader(ds, batch_size=4, num_workers=2))
    assert len(a) == len(b) == len(ds)
    for x, y in zip(a, b):
        assert x["key"] == y["key"] and int(x["view"]) == int(y["view"])
        for k in ("rgb", "coord", "mask"):
            assert torch.equal(x[k], y[k])


def test_pickle_drops_handles_and_reopens(build):
    ds = make_dataset("coord", build, "train")
    first = ds[0]
    assert len(ds.reader._handles) == 1
    clone = pickle.loads(pickle.dumps(ds))
    assert len(clone.reader._handles) == 0
    assert torch.equal(clone[0]["rgb"], first["rgb"])
    ds.reader._pid = -1  # as if this process were a forked child
    assert torch.equal(ds[0]["coord"], first["coord"]) and ds.reader._pid > 0


def test_handle_lru_is_bounded(build):
    reader = ShardReader(build, max_open=1)
    reader.read("shard-00000.h5", 0, ["key"])
    reader.read("shard-00001.h5", 0, ["key"])
    assert list(reader._handles) == ["shard-00001.h5"]
    assert reader.read("shard-00000.h5", 1, ["key"])["key"] == BuildIndex(build).keys[1]


def test_reader_keeps_no_decompressed_chunks(build):
    # the reader keeps its files and datasets open: with HDF5's chunk cache each open dataset
    # would hold the decompressed chunks it read (the memory of a pass over a build)
    reader = ShardReader(build)
    for row in range(4):
        reader.read("shard-00000.h5", row, ["rgb", "view_depth"])
    f, checked = reader._handles["shard-00000.h5"]
    assert set(checked) == {"rgb", "view_depth"}
    assert f.id.get_access_plist().get_cache()[2] == 0
    for ds, _plan in checked.values():
        assert ds.id.get_access_plist().get_chunk_cache()[1] == 0


def _flip_chunk_byte(path, name, row):
    with h5py.File(path, "r") as f:
        ds = f[name]
        info = ds.id.get_chunk_info_by_coord((row,) + (0,) * (ds.ndim - 1))
        off = info.byte_offset + info.size // 2
    with open(path, "r+b") as fh:
        fh.seek(off)
        b = fh.read(1)
        fh.seek(off)
        fh.write(bytes([b[0] ^ 0xFF]))


def test_flipped_byte_names_file_and_row(tmp_path):
    folder = make_fake_build(tmp_path / "b", n_models=6, views=2, res=16, splits=["train"] * 6)
    _flip_chunk_byte(folder / "shard-00000.h5", "rgb", 1)
    ds = make_dataset("coord", folder, "train", views="one")
    with pytest.raises(ShardError, match=r"shard-00000\.h5.*row 1 of 'rgb'"):
        ds[1]
    for i in (0, 2, 3, 4, 5):  # the rest of that shard and the other shard still read
        assert ds[i]["rgb"].shape == (3, 16, 16)
    with pytest.raises(ShardError, match=r"shard-00000\.h5.*row 1"):
        ModelRows(folder)[1]


@pytest.mark.parametrize("damage", ["truncate", "delete"])
def test_truncated_or_missing_shard(tmp_path, damage):
    folder = make_fake_build(tmp_path / "b", n_models=6, views=2, res=16)
    path = folder / "shard-00001.h5"
    if damage == "truncate":
        size = path.stat().st_size
        with open(path, "r+b") as fh:
            fh.truncate(size // 2)
    else:
        path.unlink()
    ix = BuildIndex(folder)
    assert set(ix.errors) == {"shard-00001.h5"} and "shard-00001.h5" in ix.errors["shard-00001.h5"]
    assert ix.splits[3:] == [None] * 3 and ix.splits[0] == "train"
    ds = make_dataset("coord", folder, "train", views="one")
    assert len(ds) == 2 + 3  # two train rows of shard 0, unknown rows of shard 1 kept
    assert ds[0]["key"] == ix.keys[0] and ds[1]["key"] == ix.keys[1]
    with pytest.raises(ShardError, match=r"shard-00001\.h5.*row 0"):
        ds[2]
    skip = make_dataset("coord", folder, "train", views="one", skip_unreadable=True)
    assert len(skip) == 2 and skip[1]["key"] == ix.keys[1]


def _write_stage2(folder, n=3, H=8, W=8):
    rng = np.random.default_rng(0)
    pd = rng.uniform(1.5, 2.5, (n, 8, H, W)).astype(np.float32) * (rng.random((n, 8, H, W)) > 0.5)
    vd = rng.uniform(1.5, 2.5, (n, 8, H, W)).astype(np.float32)
    pt = rng.integers(0, 256, (n, 8, H, W, 3), dtype=np.uint8)
    vt = rng.integers(0, 256, (n, 8, H, W, 3), dtype=np.uint8)
    cols = {"key": [f"c/{i}" for i in range(n)], "category": ["c"] * n, "split": ["train"] * (n - 1) + ["test"],
            "view": np.arange(n, dtype=np.int32), "source_row": np.arange(n, dtype=np.int64),
            "part_depth": pd, "part_texture": pt, "view_depth": vd, "view_texture": vt}
    folder.mkdir(parents=True)
    e = shards.write_shard(folder / shards.shard_name(0), cols, {"K": np.eye(3), "view_extrinsic": np.zeros((8, 4, 4))})
    shards.write_manifest(folder, {"schema_version": shards.SCHEMA_VERSION, "kind": "stage2", "shards": [e]})
    return cols


def test_stage2_items_channel_order(tmp_path):
    cols = _write_stage2(tmp_path / "s2")
    md = make_dataset("mdcn", tmp_path / "s2", "train")
    mt = make_dataset("mtdcn", tmp_path / "s2", "train")
    raw = make_dataset("views", tmp_path / "s2", "test")
    assert len(md) == len(mt) == 2 and len(raw) == 1
    a, b = md[1], mt[1]
    assert a["input"].shape == (8, 1, 8, 8) and b["input"].shape == (8, 4, 8, 8)
    assert a["key"] == "c/1" and a["view"] == 1
    pd = torch.from_numpy(cols["part_depth"][1])
    assert torch.equal(a["input"][:, 0], encoding.encode_depth(pd))
    assert torch.equal(a["target"][:, 0], encoding.encode_depth(torch.from_numpy(cols["view_depth"][1])))
    pt = torch.from_numpy(cols["part_texture"][1])
    for c in range(3):  # channels r, g, b, depth
        assert torch.equal(b["input"][:, c], encoding.encode_rgb(pt[..., c]))
    assert torch.equal(b["input"][:, 3], encoding.encode_depth(pd))
    assert torch.equal(b["target"][:, 1], encoding.encode_rgb(torch.from_numpy(cols["view_texture"][1][..., 1])))
    assert (a["input"][:, 0][pd == 0] == encoding.BACKGROUND).all()
    r = raw[0]
    assert np.array_equal(r["part_texture"].numpy(), cols["part_texture"][2]) and r["category"] == "c"


def test_make_dataset_rejects_unknown_kind(build):
    with pytest.raises(ValueError, match="unknown dataset kind"):
        make_dataset("depth", build)


def test_exclude_degraded_and_shards_without_the_dataset(tmp_path):
    folder = make_fake_build(tmp_path / "b", n_models=6, views=2, res=16, splits=["train"] * 6)
    ix = BuildIndex(folder)
    assert ix.degraded == [""] * 6  # shards written before the dataset existed: nothing degraded
    assert list(ix.select("train", exclude_degraded=True)) == list(range(6))
    # shard 0 (rows 0..2) gets the dataset, row 1 degraded; shard 1 stays as older builds wrote it
    with h5py.File(folder / "shard-00000.h5", "a") as f:
        f.create_dataset("degraded", data=np.array(["", "missing texture 'a.jpg'", ""], dtype=object),
                         dtype=shards.STRING_DTYPE)
    ix = BuildIndex(folder)
    assert ix.degraded == ["", "missing texture 'a.jpg'", "", "", "", ""]
    assert list(ix.select("train")) == list(range(6))
    assert list(ix.select("train", exclude_degraded=True)) == [0, 2, 3, 4, 5]
    for kind in ("coord", "gt_views"):
        ds = make_dataset(kind, folder, "train", views="one", exclude_degraded=True) if kind == "coord" \
            else make_dataset(kind, folder, "train", exclude_degraded=True)
        keys = {ds[i]["key"] for i in range(len(ds))}
        assert ix.keys[1] not in keys and len(keys) == 5
    assert len(make_dataset("coord", folder, "train", views="one")) == 6
    rows = ModelRows(folder, "train", exclude_degraded=True)
    assert len(rows) == 5 and rows[0]["degraded"] == ""
    assert ModelRows(folder, "train")[1]["degraded"] == "missing texture 'a.jpg'"
