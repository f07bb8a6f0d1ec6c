"""What training sees: seeded, shuffled DataLoader batches of every dataset kind (single process
and 2 workers) equal, bit for bit, batches built in the same order from a slow reference: h5py
reads of the rows and the numpy / recon.data.encoding item functions."""

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, RandomSampler, default_collate

from datagen import shards
from recon.data.items import coord_item_reference, encode_batch, encode_views_reference
from recon.data.datasets import make_dataset


def _stage2(folder, n=5, H=12, W=10):
    rng = np.random.default_rng(7)
    pd = (rng.uniform(1.5, 2.5, (n, 8, H, W)) * (rng.random((n, 8, H, W)) > 0.4)).astype(np.float32)
    vd = (rng.uniform(1.5, 2.5, (n, 8, H, W)) * (rng.random((n, 8, H, W)) > 0.2)).astype(np.float32)
    cols = {"key": [f"c/{i}" for i in range(n)], "category": ["c"] * n, "split": ["train"] * n,
            "view": np.arange(n, dtype=np.int32), "source_row": np.arange(n, dtype=np.int64),
            "part_depth": pd, "part_texture": rng.integers(0, 256, (n, 8, H, W, 3), dtype=np.uint8),
            "view_depth": vd, "view_texture": rng.integers(0, 256, (n, 8, H, W, 3), dtype=np.uint8)}
    folder.mkdir(parents=True)
    entries = [shards.write_shard(folder / shards.shard_name(s), {k: v[sl] for k, v in cols.items()},
                                  {"K": np.eye(3), "view_extrinsic": np.zeros((8, 4, 4)), "kind": "stage2"})
               for s, sl in enumerate((slice(0, 3), slice(3, n)))]
    shards.write_manifest(folder, {"schema_version": shards.SCHEMA_VERSION, "kind": "stage2", "shards": entries})
    return folder


def _row(ds, g, names):
    file, row = ds.index.locate(g)
    with h5py.File(ds.folder / file, "r") as f:
        return {n: f[n][row] for n in names}


def _reference_item(ds, kind, i):
    if kind == "coord":
        g, v = (int(x) for x in ds.items[i])
        r = _row(ds, g, ("rgb", "coord", "coord_mask"))
        item = coord_item_reference(r["rgb"][v], r["coord"][v], r["coord_mask"][v])
        return {**item, "key": ds.index.keys[g], "view": v}
    g = int(ds.rows[i])
    if kind == "gt_views":
        r = _row(ds, g, ("view_depth", "view_texture", "points"))
        return {"depth": torch.from_numpy(r["view_depth"]), "texture": torch.from_numpy(r["view_texture"]),
                "points": torch.from_numpy(r["points"]), "key": ds.index.keys[g], "category": ds.index.categories[g]}
    r = _row(ds, g, ("part_depth", "view_depth", "part_texture", "view_texture", "view"))
    if kind == "views":
        return {**{k: torch.from_numpy(r[k]) for k in ("part_depth", "part_texture", "view_depth", "view_texture")},
                "key": ds.index.keys[g], "category": ds.index.categories[g], "view": int(r["view"])}
    tex = kind == "mtdcn"
    return {"input": encode_views_reference(r["part_depth"], r["part_texture"] if tex else None),
            "target": encode_views_reference(r["view_depth"], r["view_texture"] if tex else None),
            "key": ds.index.keys[g], "view": int(r["view"])}


def _same_batch(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], torch.Tensor):
            x, y = a[k], b[k]
            assert x.dtype == y.dtype and x.shape == y.shape, k
            if x.dtype.is_floating_point:  # bits, so that -0.0 and NaN payloads count too
                x, y = x.view(torch.int32 if x.dtype == torch.float32 else torch.int16), \
                    y.view(torch.int32 if y.dtype == torch.float32 else torch.int16)
            assert torch.equal(x, y), k
        else:
            assert a[k] == b[k], k


@pytest.fixture(scope="module")
def folders(tmp_path_factory, fake_build):
    return {"model": fake_build(n_models=7, views=3, res=24), "stage2": _stage2(tmp_path_factory.mktemp("s2") / "s2")}


@pytest.mark.parametrize("kind", ["coord", "gt_views", "mdcn", "mtdcn", "views"])
def test_batches_equal_the_slow_reference(folders, kind):
    folder = folders["model" if kind in ("coord", "gt_views") else "stage2"]
    ds = make_dataset(kind, folder, None)
    batch_size = 4 if kind == "coord" else 2
    order = list(RandomSampler(ds, generator=torch.Generator().manual_seed(5)))
    want = [default_collate([_reference_item(ds, kind, i) for i in order[s:s + batch_size]])
            for s in range(0, len(order), batch_size)]
    for workers in (0, 2):
        sampler = RandomSampler(ds, generator=torch.Generator().manual_seed(5))  # as recon.train: a seeded order
        loader = DataLoader(ds, batch_size=batch_size, sampler=sampler, num_workers=workers)
        got = list(loader)
        assert len(got) == len(want)
        for a, b in zip(got, want):
            _same_batch(a, b)


@pytest.mark.parametrize("kind", ["coord", "mdcn", "mtdcn"])
def test_stored_items_encode_to_the_same_batches(folders, kind):
    """``encoded=False`` items, collated by the DataLoader and encoded by encode_batch (as
    training does after moving them to its device), give the encoded items' batches bit for bit:
    the torch encoding against the compiled one of the workers."""
    folder = folders["model" if kind == "coord" else "stage2"]
    batch_size = 4 if kind == "coord" else 2

    def batches(encoded, workers):
        ds = make_dataset(kind, folder, None, encoded=encoded)
        sampler = RandomSampler(ds, generator=torch.Generator().manual_seed(5))
        return list(DataLoader(ds, batch_size=batch_size, sampler=sampler, num_workers=workers))

    want = batches(True, 0)
    for workers in (0, 2):
        got = batches(False, workers)
        stored = got[0]["rgb"] if kind == "coord" else got[0]["part_depth"]
        assert stored.dtype == (torch.uint8 if kind == "coord" else torch.float32)
        assert len(got) == len(want)
        for a, b in zip(got, want):
            _same_batch(encode_batch(kind, a), b)


def test_encode_batch_refuses_other_kinds():
    with pytest.raises(ValueError, match="encode_batch: kind must be one of"):
        encode_batch("views", {})
