"""The shard schema: file names, required datasets of model and stage-2 shards, HDF5 format
bounds and compression, :class:`ShardError`."""

from __future__ import annotations

from dataclasses import dataclass

import h5py
import numpy as np

from common.errors import expected

#: The schema of model shards and of every manifest (2: every shard carries its per-dataset
#: checksums and the gzip filters of :data:`COMPRESSION`; folders of 1 are refused, see
#: :func:`datagen.shards.manifest.read_manifest`).
SCHEMA_VERSION = 2
#: The schema of stage-2 shards (their attribute ``stage2_schema_version`` and the manifest's).
STAGE2_SCHEMA_VERSION = 2
MANIFEST = "manifest.yaml"
#: Shards are written as ``<final name><PARTIAL_SUFFIX>-<random>``; a leftover matches ``*.partial*``.
PARTIAL_SUFFIX = ".partial"
#: Shard attribute holding the per-dataset and per-attribute checksums (JSON).
CHECKSUMS_ATTR = "checksums"
CHECKSUMS_VERSION = 1

@dataclass(frozen=True)
class Column:
    """One dataset of a shard: the one place that says what it holds.

    ``dims`` names the dimensions (``N`` rows, ``Vi`` input views, ``8`` the fixed views,
    ``H`` x ``W`` the resolution, ``P`` stored points, numbers for fixed sizes); ``dtype`` is
    numpy's name, or ``str`` for UTF-8 strings. Chunks follow from the shape (:attr:`chunking`)."""

    name: str
    dtype: str
    dims: tuple
    meaning: str
    required: bool = True
    unit: str = ""
    group: str = "model"
    """where DESIGN.md lists it: ``model`` (the required datasets), ``extra`` (the build's checks
    and material notes), ``photo`` (rows of a Pix3D photo build), ``stage2``."""

    @property
    def ndim(self) -> int:
        return len(self.dims)

    @property
    def shape_text(self) -> str:
        """The named shape as DESIGN.md writes it: ``(N,)``, ``(N, Vi, H, W, 3)``."""
        return f"({self.dims[0]},)" if self.ndim == 1 else f"({', '.join(map(str, self.dims))})"

    @property
    def chunking(self) -> str:
        """How the writer chunks it: one (row, view) per chunk for image stacks (4 or more
        dimensions), one row per chunk for other arrays, one chunk for 1-D columns."""
        return "row, view" if self.ndim >= 4 else "row" if self.ndim >= 2 else "whole"

    def shape(self, sizes: dict) -> tuple:
        """The trailing shape of one row, its named dimensions taken from ``sizes``."""
        return tuple(d if isinstance(d, int) else int(sizes[d]) for d in self.dims[1:])

    def numpy_dtype(self):
        return str if self.dtype == "str" else np.dtype(self.dtype)


def _columns(*cols: Column) -> dict[str, Column]:
    return {c.name: c for c in cols}


#: The datasets of a model shard (one row per model; ``required=False``: written by the builds
#: of this version, or by Pix3D photo builds only, and read when present).
MODEL_COLUMNS = _columns(
    Column("key", "str", ("N",), '`"<synset>/<model_id>"` or another stable source id'),
    Column("category", "str", ("N",), "human-readable category name"),
    Column("split", "str", ("N",), "`train`, `val` or `test`"),
    Column("rgb", "uint8", ("N", "Vi", "H", "W", 3), "Mitsuba renders of the input views (sRGB)"),
    Column("mask", "bool", ("N", "Vi", "H", "W"), "object silhouette of the input views"),
    Column("in_extrinsic", "float32", ("N", "Vi", 4, 4), "world-to-camera of the input views"),
    Column("coord", "float16", ("N", "Vi", "H", "W", 3),
           "object coordinates of the visible surface, 0 where empty", unit="object units"),
    Column("coord_mask", "bool", ("N", "Vi", "H", "W"), "where `coord` is valid"),
    Column("view_depth", "float32", ("N", 8, "H", "W"),
           "ground-truth depth of the 8 fixed views, 0 where empty", unit="camera z, object units"),
    Column("view_texture", "uint8", ("N", 8, "H", "W", 3), "ground-truth texture of the 8 fixed views"),
    Column("points", "float32", ("N", "P", 6), "sampled surface points: xyz then rgb in [0, 1]"),
    Column("gt_off_fraction", "float32", ("N",), "fraction of ray-cast object pixels of the 8 fixed views "
           "where `view_depth` is empty or off by more than 0.02", required=False, group="extra"),
    Column("coord_off_fraction", "float32", ("N",),
           "the same for the input views' point-projected depth behind `coord`", required=False, group="extra"),
    Column("silhouette_iou", "float32", ("N",), "IoU of `mask` and the ray-cast hit mask at the check's pixels",
           required=False, group="extra"),
    Column("degraded", "str", ("N",), "why a default material stands in (a missing MTL file or texture "
           "image), empty when none", required=False, group="extra"),
    Column("in_intrinsic", "float32", ("N", 1, 3, 3), "intrinsics of the prepared photo (`K'`)",
           required=False, group="photo"),
    Column("points_1024", "float32", ("N", 1024, 6), "a second surface sample: the paper's Table 3 protocol",
           required=False, group="photo"),
    Column("photo_mask_iou", "float32", ("N",), "IoU of `coord_mask` with the photo's mask", required=False,
           group="photo"),
    Column("photo_box", "int32", ("N", 3), "the crop in photo pixels: x0, y0, side", required=False,
           unit="photo pixels", group="photo"),
    Column("photo_size", "int32", ("N", 2), "the photo's width and height", required=False, unit="photo pixels",
           group="photo"),
)
#: The datasets of a stage-2 shard (``recon stage2``: one row per (model, input view)).
STAGE2_SCHEMA = _columns(
    *(MODEL_COLUMNS[k] for k in ("key", "category", "split")),
    Column("view", "int32", ("N",), "input view of the source row the partial views come from", group="stage2"),
    Column("source_row", "int64", ("N",), "global row index in the source model build", group="stage2"),
    Column("part_depth", "float32", ("N", 8, "H", "W"), "camera z of the projected partial cloud, 0 empty",
           unit="camera z, object units", group="stage2"),
    Column("part_texture", "uint8", ("N", 8, "H", "W", 3), "colour of the projected partial cloud, 0 empty",
           group="stage2"),
    Column("view_depth", "float32", ("N", 8, "H", "W"), "ground-truth depth, copied from the source",
           unit="camera z, object units", group="stage2"),
    Column("view_texture", "uint8", ("N", 8, "H", "W", 3), "ground-truth texture, copied from the source",
           group="stage2"),
)


def _required(columns: dict[str, Column]) -> dict[str, tuple[str, int]]:
    return {c.name: (c.dtype, c.ndim) for c in columns.values() if c.required}


#: Datasets every model shard must hold, with (dtype kind, ndim) as stored.
REQUIRED = _required(MODEL_COLUMNS)
#: What a stage-2 shard must hold, as (dtype kind, ndim) like :data:`REQUIRED`.
STAGE2_REQUIRED = _required(STAGE2_SCHEMA)
#: Datasets of a stage-2 shard besides ``key``, ``category``, ``split``: dtype and what it holds.
STAGE2_COLUMNS = {c.name: (c.dtype, f"{c.shape_text} {c.meaning}")
                  for c in STAGE2_SCHEMA.values() if c.name not in ("key", "category", "split")}


def empty_shapes(columns: dict[str, Column], sizes: dict, groups=None) -> dict:
    """name -> (trailing shape, dtype) of the array ``columns`` (those of ``groups``, default all),
    what a writer needs to write a shard of no rows; named dimensions from ``sizes``."""
    return {c.name: (c.shape(sizes), c.numpy_dtype()) for c in columns.values()
            if (groups is None or c.group in groups) and c.name not in ("key", "category", "split")}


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
