"""recon.data.fastread against its references: h5py's reads (every dtype, filter set and index form
the shards use, plus kinds it must leave to h5py) and recon.data.encoding (every uint8 and float16
value, every float32 depth from 1 to 4)."""

import h5py
import numpy as np
import pytest
import torch

from datagen import shards
from recon.data import encoding, fastread
from recon.data.items import coord_item, coord_item_reference, encode_views, encode_views_reference

pytestmark = pytest.mark.skipif(not fastread.AVAILABLE, reason="numba is absent: the reader uses h5py")


def _bits(a):
    a = a.numpy() if isinstance(a, torch.Tensor) else np.asarray(a)
    return a.view(np.uint8) if a.dtype == np.bool_ else a.view(np.dtype(f"u{a.dtype.itemsize}"))


def _same(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    assert np.array_equal(_bits(a), _bits(b))


def _columns(rng, n=3):
    return {
        "rgb": rng.integers(0, 256, (n, 2, 5, 7, 3), dtype=np.uint8),
        "mask": rng.random((n, 2, 5, 7)) > 0.5,
        "coord": rng.normal(size=(n, 2, 5, 7, 3)).astype(np.float16),
        "depth": (rng.uniform(1.5, 2.5, (n, 8, 5, 7)) * (rng.random((n, 8, 5, 7)) > 0.3)).astype(np.float32),
        "points": rng.normal(size=(n, 11, 6)).astype(np.float32),
        "wide": rng.integers(-2**62, 2**62, (n, 2, 3, 3), dtype=np.int64),  # 8-byte elements
        "odd": rng.integers(0, 256, (n, 7, 5), dtype=np.uint8),  # 35-byte chunks: an odd checksum length
        "one_view": rng.integers(0, 256, (n, 1, 4, 4, 3), dtype=np.uint8),  # a build of one input view
    }


@pytest.mark.parametrize("compression,shuffle", [("gzip", True), ("gzip", False), (None, None)])
def test_read_equals_h5py(tmp_path, compression, shuffle):
    rng = np.random.default_rng(0)
    cols = _columns(rng)
    path = tmp_path / "s.h5"
    shards.write_shard(path, {"key": ["a", "b", "c"], **cols}, compression=compression, shuffle=shuffle)
    with h5py.File(path, "r") as f:
        for name in cols:
            ds = f[name]
            p = fastread.plan(ds)
            if compression is None:  # contiguous: nothing for the chunk path
                assert p is None
                continue
            assert p is not None and p.deflate and p.fletcher and p.shuffle == shuffle
            for row in range(3):
                _same(fastread.read(ds, p, (row,)), ds[row])
                if ds.ndim >= 4:
                    for v in range(ds.shape[1]):
                        _same(fastread.read(ds, p, (row, v)), ds[row, v])
            assert fastread.read(ds, p, (3,)) is None  # out of range: h5py raises
        assert fastread.plan(f["key"]) is None  # strings
        if compression:
            assert fastread.plan(f["one_view"]).lead == 2 and fastread.plan(f["depth"]).lead == 2
            assert fastread.plan(f["points"]).lead == 1


def test_a_shard_of_one_row(tmp_path):
    rng = np.random.default_rng(5)
    a = rng.normal(size=(1, 1, 6, 6, 3)).astype(np.float16)
    shards.write_shard(tmp_path / "s.h5", {"coord": a})
    with h5py.File(tmp_path / "s.h5", "r") as f:
        p = fastread.plan(f["coord"])
        assert p is not None and p.lead == 2
        _same(fastread.read(f["coord"], p, (0, 0)), a[0, 0])
        _same(fastread.read(f["coord"], p, (0,)), a[0])


def test_fletcher_only_and_other_layouts_left_to_h5py(tmp_path):
    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, (4, 7, 5), dtype=np.uint8)
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f.create_dataset("fletcher", data=a, chunks=(1, 7, 5), fletcher32=True)  # no compression
        f.create_dataset("plain", data=a, chunks=(1, 7, 5))
        f.create_dataset("two_rows", data=a, chunks=(2, 7, 5), compression="gzip")
        f.create_dataset("part", data=a, chunks=(1, 7, 2), compression="gzip")
        f.create_dataset("lzf", data=a, chunks=(1, 7, 5), compression="lzf")
        f.create_dataset("level9", data=a, chunks=(1, 7, 5), compression="gzip", compression_opts=9, shuffle=True,
                         fletcher32=True)
    with h5py.File(tmp_path / "x.h5", "r") as f:
        for name in ("fletcher", "plain", "level9"):
            p = fastread.plan(f[name])
            assert p is not None
            for row in range(4):
                _same(fastread.read(f[name], p, (row,)), a[row])
        for name in ("two_rows", "part", "lzf"):
            assert fastread.plan(f[name]) is None


def _flip_stored_byte(path, name, chunk, at=0.5):
    with h5py.File(path, "r") as f:
        info = f[name].id.get_chunk_info_by_coord(chunk)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + int(info.size * at))
        b = fh.read(1)
        fh.seek(info.byte_offset + int(info.size * at))
        fh.write(bytes([b[0] ^ 0x5A]))


@pytest.mark.parametrize("at", [0.0, 0.5, 0.999])  # the zlib header, the stream, the checksum
def test_corrupt_chunk_is_left_to_h5py(tmp_path, at):
    rng = np.random.default_rng(2)
    path = tmp_path / "s.h5"
    shards.write_shard(path, {"rgb": rng.integers(0, 256, (2, 2, 16, 16, 3), dtype=np.uint8)})
    _flip_stored_byte(path, "rgb", (1, 0, 0, 0, 0), at)
    with h5py.File(path, "r") as f:
        ds = f["rgb"]
        p = fastread.plan(ds)
        assert fastread.read(ds, p, (1, 0)) is None and fastread.read(ds, p, (1,)) is None
        with pytest.raises(OSError):
            ds[1, 0]
        _same(fastread.read(ds, p, (1, 1)), ds[1, 1])  # the other chunks still decode


def test_coord_item_every_uint8_and_float16():
    rng = np.random.default_rng(3)
    H, W = 96, 228  # 65,664 pixels x 3 channels: every float16 bit pattern, every uint8
    bits = np.concatenate([np.arange(1 << 16, dtype=np.uint16), rng.integers(0, 1 << 16, H * W * 3 - (1 << 16),
                                                                             dtype=np.uint16)])
    rng.shuffle(bits)
    coord = bits.view(np.float16).reshape(H, W, 3)
    rgb = (np.arange(H * W * 3) % 256).astype(np.uint8).reshape(H, W, 3)
    for mask in (rng.random((H, W)) > 0.5, np.ones((H, W), bool)):
        got, want = coord_item(rgb, coord, mask), coord_item_reference(rgb, coord, mask)
        for k in ("rgb", "coord", "mask"):
            _same(got[k], want[k])
    # views (non-contiguous inputs) too
    got = coord_item(rgb[:, ::2], coord[:, ::2], mask[:, ::2])
    want = coord_item_reference(rgb[:, ::2], coord[:, ::2], mask[:, ::2])
    for k in ("rgb", "coord", "mask"):
        _same(got[k], want[k])
    assert fastread.coord_tensors(rgb, coord.astype(np.float32), mask) is None  # other dtypes: the reference


def test_encode_views_every_depth_from_1_to_4_and_every_texel():
    lo, hi = np.float32(1.0).view(np.uint32), np.float32(4.0).view(np.uint32)
    z = np.arange(lo, hi, dtype=np.uint32).view(np.float32)  # 2**24 depths: every float32 in [1, 4)
    special = np.array([0.0, -0.0, -1.5, np.nan, np.inf, -np.inf, 1e-45, 1.48, 2.52, 100.0], np.float32)
    z = np.concatenate([special, z])
    z = z[: len(z) // 4096 * 4096].reshape(-1, 64, 64)
    _same(encode_views(z, None), encode_views_reference(z, None))
    want = encoding.encode_depth(torch.from_numpy(z))
    _same(encode_views(z, None)[:, 0], want)
    rng = np.random.default_rng(4)
    d = z[:8, :16, :16].copy()
    tex = (np.arange(8 * 16 * 16 * 3) % 256).astype(np.uint8).reshape(8, 16, 16, 3)
    rng.shuffle(tex.reshape(-1))
    _same(encode_views(d, tex), encode_views_reference(d, tex))
    _same(encode_views(d.astype(np.float64), tex), encode_views_reference(d, tex))  # other dtypes: the reference
