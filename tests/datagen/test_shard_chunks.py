"""Chunks compressed by :mod:`datagen.shards.chunks` (libdeflate, threads) against HDF5's own
filter pipeline: the same datasets, filters and values, and HDF5's shuffle and Fletcher-32."""

import h5py
import numpy as np
import pytest

from datagen import shards
from datagen.shards import chunks

pytestmark = pytest.mark.skipif(not chunks.AVAILABLE, reason="numba or deflate is not installed")


def _pipeline(ds):
    """(filter code, flags, client values) of every filter of a dataset, in order."""
    pl = ds.id.get_create_plist()
    return [pl.get_filter(i)[:3] for i in range(pl.get_nfilters())]


@pytest.mark.parametrize("dtype, shape", [(np.uint8, (1, 1001)), (np.float16, (1, 7, 3)), (np.float32, (1, 333, 6)),
                                          (np.int64, (1, 5)), (np.float64, (1, 1)), (bool, (1, 17, 9))])
def test_shuffle_and_fletcher32_equal_hdf5s(tmp_path, dtype, shape):
    """Without deflate, a chunk HDF5 stores is the shuffled bytes then the Fletcher-32 of them
    (little-endian): both computed here must equal what libhdf5 wrote (odd byte counts
    included)."""
    rng = np.random.default_rng(3)
    a = (rng.random(shape) * 200).astype(dtype)
    with h5py.File(tmp_path / "f.h5", "w") as f:
        f.create_dataset("x", data=a, chunks=shape, shuffle=True, fletcher32=True)
        _, stored = f["x"].id.read_direct_chunk((0,) * len(shape))
    raw = np.ascontiguousarray(a).reshape(-1).view(np.uint8)
    body = chunks.shuffle_bytes(raw, a.dtype.itemsize).tobytes()
    assert stored[:-4] == body
    assert stored[-4:] == chunks.fletcher32(body).to_bytes(4, "little")
    assert chunks.fletcher32(stored[:-4]) == chunks.fletcher32(np.frombuffer(body, np.uint8))


def _columns(rng):
    return {
        "key": ["a", "b", "é"],
        "rgb": rng.integers(0, 256, (3, 4, 8, 8, 3), dtype=np.uint8),
        "mask": rng.random((3, 4, 8, 8)) > 0.5,
        "coord": rng.normal(size=(3, 4, 8, 8, 3)).astype(np.float16),
        "view_depth": np.where(rng.random((3, 2, 8, 8)) > 0.3, rng.random((3, 2, 8, 8)), 0).astype(np.float32),
        "points": rng.normal(size=(3, 50, 6)).astype(np.float32),
        "ids": rng.integers(-2**40, 2**40, (3, 7)),
        "flat": rng.random(3).astype(np.float32),  # 1-D: contiguous, no filters
        "strided": rng.normal(size=(3, 10, 4))[:, ::2, :],  # not C-contiguous on input
        "empty": np.zeros((3, 0, 4), np.float32),  # no chunks
    }


def test_direct_chunks_equal_hdf5s_pipeline(tmp_path):
    """``encoder="auto"`` against ``encoder="hdf5"`` (HDF5's filters): every dataset has the same
    dtype, shape, chunks, filter pipeline and values, the files the same attributes (the
    per-dataset checksums included); the direct file verifies and reads the same through
    h5py without our code."""
    cols = _columns(np.random.default_rng(0))
    ref = shards.write_shard(tmp_path / "ref.h5", cols, {"note": "x", "K": np.eye(3)}, encoder="hdf5")
    new = shards.write_shard(tmp_path / "new.h5", cols, {"note": "x", "K": np.eye(3)})
    assert ref["rows"] == new["rows"] == 3
    with h5py.File(tmp_path / "ref.h5", "r") as a, h5py.File(tmp_path / "new.h5", "r") as b:
        assert list(a) == list(b)
        for k in a:
            x, y = a[k], b[k]
            assert (x.dtype, x.shape, x.chunks) == (y.dtype, y.shape, y.chunks), k
            assert _pipeline(x) == _pipeline(y), k
            assert x.id.get_create_plist().get_layout() == y.id.get_create_plist().get_layout(), k
            if x.dtype.kind == "O":
                assert list(x[()]) == list(y[()]), k
            else:
                assert x[()].tobytes() == y[()].tobytes(), k
        assert sorted(a.attrs) == sorted(b.attrs)
        for k in a.attrs:
            assert np.array_equal(a.attrs[k], b.attrs[k]), k
        assert a.attrs["checksums"] == b.attrs["checksums"]
        assert not shards.checksum_problems(b, tmp_path / "new.h5")
        # the stored chunks are libdeflate's: another byte stream, the same filters
        assert b["rgb"].compression == "gzip" and b["rgb"].shuffle and b["rgb"].fletcher32
        assert b["rgb"].chunks == (1, 1, 8, 8, 3)


def test_one_thread_and_two_give_the_same_file(tmp_path, monkeypatch):
    from datagen.shards import writer

    cols = _columns(np.random.default_rng(1))
    monkeypatch.setattr(writer, "_encode_threads", lambda: 1)
    one = shards.write_shard(tmp_path / "one.h5", cols)
    monkeypatch.setattr(writer, "_encode_threads", lambda: 2)
    two = shards.write_shard(tmp_path / "two.h5", cols)
    assert one["sha256"] == two["sha256"]  # chunks written in order whatever the threads


def test_unknown_encoder_refused(tmp_path):
    with pytest.raises(ValueError, match="encoder must be"):
        shards.write_shard(tmp_path / "shard-00000.h5", {"a": np.zeros((2, 3))}, encoder="zlib")
    assert not list(tmp_path.iterdir())


def test_chunk_offsets_of_the_shard_layout_only():
    assert chunks.chunk_offsets((2, 3, 4, 5), (1, 1, 4, 5)) == [(i, j, 0, 0) for i in range(2) for j in range(3)]
    assert chunks.chunk_offsets((2, 6), (1, 6)) == [(0, 0), (1, 0)]
    assert chunks.chunk_offsets((2, 6), (1, 3)) is None
    assert chunks.chunk_offsets((2, 0, 3), (1, 0, 3)) is None
