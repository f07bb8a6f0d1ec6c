"""Shard compression: the default filter is one HDF5 ships (HDF5's own tools read the shards
without h5py's bundled filters); folders of schema 1 (LZF) are refused in one line."""

import shutil
import subprocess

import h5py
import numpy as np
import pytest

from datagen import shards
from datagen.shards.verify import verify
from recon.data.datasets import CoordDataset, ModelRows
from tests.shardfixtures import as_schema_1, make_fake_build


def _filters(path):
    with h5py.File(path, "r") as f:
        return {k: (f[k].compression, f[k].compression_opts, f[k].shuffle, f[k].fletcher32)
                for k in f if f[k].ndim >= 2}


def test_default_filter_is_gzip_with_shuffle(tmp_path):
    folder = make_fake_build(tmp_path / "d", n_models=3)
    c = shards.COMPRESSION
    got = _filters(folder / "shard-00000.h5")
    assert got and set(got.values()) == {(c["filter"], c["level"], c["shuffle"], c["fletcher32"])}
    assert c["filter"] == "gzip"  # HDF5's built-in deflate, not a filter plugin


def test_unknown_filter_refused(tmp_path):
    with pytest.raises(ValueError, match="compression must be"):
        shards.write_shard(tmp_path / "shard-00000.h5", {"a": np.zeros((2, 3))}, compression="szip")
    assert not list(tmp_path.iterdir())  # nothing left behind


def test_lzf_folders_of_schema_1_are_refused_in_one_line(tmp_path):
    """Builds of schema 1 wrote LZF (and no per-dataset checksums): every reader refuses such a
    folder in one line naming the command that rebuilds it."""
    old = as_schema_1(make_fake_build(tmp_path / "lzf", n_models=5, views=2, seed=3), lzf=True)
    assert {v[0] for v in _filters(old / "shard-00000.h5").values()} == {"lzf"}
    [problem] = verify(old)
    assert "schema_version 1" in problem and "python -m datagen build fake --out NEW_FOLDER" in problem
    assert "\n" not in problem
    for read in (lambda: CoordDataset(old, split=None), lambda: ModelRows(old)):
        with pytest.raises(shards.ShardError) as e:
            read()
        assert str(e.value) == problem


H5DUMP = shutil.which("h5dump")


@pytest.mark.skipif(H5DUMP is None, reason="h5dump (Debian package hdf5-tools, scripts/setup.sh) is not installed")
def test_hdf5_tools_read_a_shard_without_h5py(tmp_path):
    """HDF5's own h5dump (the system libhdf5, none of h5py's filters) decodes every array
    dataset of a shard to the values h5py reads."""
    folder = make_fake_build(tmp_path / "d", n_models=3, views=2)
    path = folder / "shard-00000.h5"
    with h5py.File(path, "r") as f:
        want = {k: f[k][()] for k in f if f[k].ndim >= 2}
    assert {"rgb", "coord", "coord_mask", "view_depth", "points"} <= set(want)
    for name, values in want.items():
        out = tmp_path / f"{name}.bin"
        # -b NATIVE: the raw values in this machine's byte order (the filters are undone by libhdf5)
        r = subprocess.run([H5DUMP, "-d", f"/{name}", "-b", "NATIVE", "-o", str(out), str(path)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, f"h5dump failed on {name}: {r.stderr.strip()[:300]}"
        raw = np.fromfile(out, dtype=values.dtype)
        if values.dtype == np.float16 and raw.size == 2 * values.size:
            # HDF5 before 1.14.4 has no native half type: h5dump converts to float (exact)
            raw, values = np.fromfile(out, dtype=np.float32), values.astype(np.float32)
        np.testing.assert_array_equal(raw.reshape(values.shape), values, err_msg=name)
