"""The shard schema: file names, required datasets of model and stage-2 shards, HDF5 format
bounds and compression, :class:`ShardError`."""

from __future__ import annotations

import h5py

from common.errors import expected

SCHEMA_VERSION = 1
MANIFEST = "manifest.yaml"
#: Shards are written as ``<final name><PARTIAL_SUFFIX>-<random>``; a leftover matches ``*.partial*``.
PARTIAL_SUFFIX = ".partial"
#: Shard attribute holding the per-dataset and per-attribute checksums (JSON).
CHECKSUMS_ATTR = "checksums"
CHECKSUMS_VERSION = 1

#: Datasets every model shard must hold, with (dtype kind, ndim) as stored.
REQUIRED = {
    "key": ("str", 1),
    "category": ("str", 1),
    "split": ("str", 1),
    "rgb": ("uint8", 5),
    "mask": ("bool", 4),
    "in_extrinsic": ("float32", 4),
    "coord": ("float16", 5),
    "coord_mask": ("bool", 4),
    "view_depth": ("float32", 4),
    "view_texture": ("uint8", 5),
    "points": ("float32", 3),
}
#: Datasets of a stage-2 shard (besides ``key``, ``category``, ``split``): dtype and what it holds.
STAGE2_COLUMNS = {
    "view": ("int32", "(N,) input view of the source row the partial views come from"),
    "source_row": ("int64", "(N,) global row index in the source model build"),
    "part_depth": ("float32", "(N, 8, H, W) camera z of the projected partial cloud, 0 empty"),
    "part_texture": ("uint8", "(N, 8, H, W, 3) colour of the projected partial cloud, 0 empty"),
    "view_depth": ("float32", "(N, 8, H, W) ground-truth depth, copied from the source"),
    "view_texture": ("uint8", "(N, 8, H, W, 3) ground-truth texture, copied from the source"),
}
#: What a stage-2 shard must hold, as (dtype kind, ndim) like :data:`REQUIRED`.
STAGE2_REQUIRED = {
    "key": ("str", 1), "category": ("str", 1), "split": ("str", 1), "view": ("int32", 1),
    "source_row": ("int64", 1), "part_depth": ("float32", 4), "part_texture": ("uint8", 5),
    "view_depth": ("float32", 4), "view_texture": ("uint8", 5),
}
STRING_DTYPE = h5py.string_dtype("utf-8")
#: HDF5 file-format bounds of the shards: the 1.10 format (chunk indexes for random access)
#: and nothing newer, so that HDF5 1.10 and later read them (h5py's own library is newer; with
#: "latest" its files do not open in Debian 12's HDF5 1.10 tools).
LIBVER = ("v110", "v110")
#: The filters :func:`write_shard` applies by default to every array dataset, as the manifest
#: names them. Deflate (gzip) ships with every HDF5 build, so HDF5's own tools, HDFView and the
#: C, MATLAB and Julia readers open the shards without plugins (LZF needs h5py's). Level 1 with
#: shuffle: in ``bench/read.py`` on 256 px models it is about 20% smaller than LZF and reads as
#: fast or faster; higher levels save at most 8% more, write up to 12 times slower, read no faster.
COMPRESSION = {"filter": "gzip", "level": 1, "shuffle": True, "fletcher32": True,
               "chunks": "one row per chunk; image stacks one (row, view) per chunk"}


@expected
class ShardError(RuntimeError):
    """A shard or manifest is missing, corrupt or not of this schema; the message names the file (and row)."""


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.h5"
