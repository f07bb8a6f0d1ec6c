"""The shard reader checks each dataset's checksum before its first read in a process, and only
the datasets it reads: an altered dataset is refused naming it; a coord training reader, which
never reads it, is not held up by it."""

import h5py
import pytest

from datagen.shards import ShardError
from recon.data.datasets import CoordDataset, GTViewsDataset
from tests.shardfixtures import make_fake_build


def test_altered_dataset_refused_when_read_and_only_then(tmp_path):
    folder = make_fake_build(tmp_path / "b", n_models=4, views=2, res=16, splits=["train"] * 4)
    with h5py.File(folder / "shard-00000.h5", "r+") as f:  # HDF5 rewrites the chunk's fletcher32
        f["points"][1, 0, 0] += 1.0
    coord = CoordDataset(folder, split=None)
    for i in range(len(coord)):  # rgb, coord, coord_mask: unaltered, read
        assert coord[i]["rgb"].shape == (3, 16, 16)
    gt = GTViewsDataset(folder, split=None)
    with pytest.raises(ShardError, match=r"shard-00000\.h5.*'points' does not match its checksum"):
        gt[0]
    assert gt[3]["points"].shape[1] == 6  # the other shard reads
    coord.reader.close()
    gt.reader.close()
    with h5py.File(folder / "shard-00001.h5", "r+") as f:
        f["coord"][0, 1, 2, 2, 0] += 1.0
    with pytest.raises(ShardError, match=r"shard-00001\.h5.*'coord' does not match its checksum"):
        CoordDataset(folder, split=None)[5]
