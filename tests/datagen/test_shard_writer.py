"""``datagen.shards.ShardWriter``: rows in, shards out."""

import numpy as np
import pytest

from datagen import shards


def _row(i):
    return {"a": np.full((2, 3), i, np.float64), "b": np.array([i, -i], np.int16)}


def test_rows_are_cut_into_shards_in_order_with_their_dtypes(tmp_path):
    with shards.ShardWriter(tmp_path, 2, {"note": "x"}, dtypes={"b": np.int32, "a": np.float32}) as w:
        for i in range(5):
            w.add(f"k{i}", "chair", "train", **_row(i))
    assert [e["file"] for e in w.entries] == ["shard-00000.h5", "shard-00001.h5", "shard-00002.h5"]
    assert [e["rows"] for e in w.entries] == [2, 2, 1]
    with shards.open_shard(tmp_path / "shard-00001.h5") as f:
        assert [k.decode() if isinstance(k, bytes) else k for k in f["key"][()]] == ["k2", "k3"]
        assert f["a"].dtype == np.float32 and f["b"].dtype == np.int32
        assert np.array_equal(f["a"][1], np.full((2, 3), 3, np.float32)) and f.attrs["note"] == "x"
        assert not shards.checksum_problems(f, tmp_path / "shard-00001.h5")


def test_an_empty_block_writes_one_empty_shard_only_with_empty_shapes(tmp_path):
    with shards.ShardWriter(tmp_path / "none", 4):
        pass
    assert not (tmp_path / "none").exists() or not list((tmp_path / "none").iterdir())
    (tmp_path / "e").mkdir()
    with shards.ShardWriter(tmp_path / "e", 4, first_index=7,
                            empty_shapes={"a": ((2, 3), np.float32)}) as w:
        pass
    assert [e["file"] for e in w.entries] == ["shard-00007.h5"] and w.entries[0]["rows"] == 0
    with shards.open_shard(tmp_path / "e" / "shard-00007.h5") as f:
        assert f["a"].shape == (0, 2, 3)


def test_an_exception_writes_nothing_more(tmp_path):
    with pytest.raises(RuntimeError):
        with shards.ShardWriter(tmp_path, 3) as w:
            w.add("k0", "chair", "train", **_row(0))
            raise RuntimeError("stop")
    assert w.entries == [] and not list(tmp_path.glob("shard-*"))
