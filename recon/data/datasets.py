"""PyTorch datasets over built dataset folders and stage-2 folders (public API: ``__all__``; the rows
they read: :mod:`recon.data.index`, the encodings of their items: :mod:`recon.data.items`).

A folder is ``manifest.yaml`` plus ``shard-NNNNN.h5`` files (docs/DESIGN.md
"Shards"; stage-2 folders: docs/ARCHITECTURE.md). :class:`BuildIndex` maps a
global row index to (shard file, row) and knows every row's key, category and
split. The datasets read single rows on demand:

* HDF5 handles are opened lazily, in the process that reads (a DataLoader worker),
  kept in a small LRU, never pickled, and dropped after a fork (pid check), so
  the datasets work with ``DataLoader(num_workers > 0)``.
* Reads of whole chunks (every training read: one (row, view) of an image stack, or
  one row's 8 fixed views) are decoded by :mod:`recon.data.fastread`: the same values as
  h5py's read in 0.3 to 0.5 of its time (``bench/read.py``); h5py reads everything
  else, and any chunk that path cannot decode, and so reports its fault.
* A missing or corrupt shard raises :class:`datagen.shards.ShardError` naming the
  file and the row when the row is read; rows of other shards stay readable.
  Corrupt includes altered: the per-dataset and per-attribute checksums a shard
  carries (:func:`datagen.shards.check_once`) are checked lazily, once per shard
  and dataset per process: its string columns and attributes when the index is
  built, each other dataset before the first read of one of its rows (so a coord
  training worker checks ``rgb``, ``coord`` and ``coord_mask`` only: what it
  reads); a shard without them is refused. A folder of an earlier schema version
  is refused when its index is built (:func:`datagen.shards.read_manifest`). A
  shard whose string columns cannot be read at indexing time is logged; its rows
  keep their place (split unknown, so they pass every split filter and the error
  surfaces on access) unless ``skip_unreadable=True`` drops them.
* Degraded models (rendered with a default material because their MTL file or
  texture image was missing; the shard's ``degraded`` dataset holds the reason,
  empty when fine) are kept by default; ``exclude_degraded=True`` (every dataset
  here and :func:`make_dataset`) drops them. Shards written before that dataset
  existed read as having no degraded rows.

Kinds of :func:`make_dataset` (all tensors; encodings from :mod:`recon.data.encoding`:
colours ``x / 127.5 - 1`` in [-1, 1], depth ``(z - 1.4) / 1.2`` with -1 where empty).
Units are those of the normalised object frame (bounding-box diagonal 1, centred);
depth is camera z of the 8 fixed views (``view_extrinsic``, OpenCV axes), 0 where empty:

* ``"coord"`` (model build, :class:`CoordDataset`): ``rgb`` (3, H, W) float32 encoded,
  ``coord`` (3, H, W) float32 raw object-frame xyz (0 where empty), ``mask`` (H, W) bool
  (``coord_mask``), ``key`` str, ``view`` int (the input view).
* ``"mdcn"`` / ``"mtdcn"`` (stage-2 folder, :class:`Stage2Dataset`): ``input`` and
  ``target`` (8, C, H, W) float32 with C = 1 (encoded depth) or C = 4 (r, g, b, depth;
  encoded), from ``part_*`` and ``view_*`` respectively; ``key``, ``view``.
* ``"views"`` (stage-2 folder): the raw maps, ``part_depth`` / ``view_depth``
  (8, H, W) float32 camera z, ``part_texture`` / ``view_texture`` (8, H, W, 3) uint8,
  ``key``, ``category``, ``view``.
* ``"gt_views"`` (model build, :class:`GTViewsDataset`): ``depth`` (8, H, W) float32,
  ``texture`` (8, H, W, 3) uint8, ``points`` (P, 6) float32, ``key``, ``category``.

A DataLoader's default collation stacks these into batches with a leading batch axis
(strings into lists). ``encoded=False`` (coord, mdcn, mtdcn) gives the items as stored
instead, and :func:`encode_batch` encodes their batch where it is used (training does so on
its device: a worker hands over 2.5x fewer bytes per coord image, ``bench/train_throughput.py``).
:class:`ModelRows` gives a model's raw arrays (numpy, as stored).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from datagen.shards import ShardError, schema
from recon.data.index import BuildIndex, ShardReader
from recon.data.items import coord_item, encode_views


__all__ = ["CoordDataset", "GTViewsDataset", "MODEL_COLUMNS", "ModelRows", "Stage2Dataset", "make_dataset",
           "split_counts"]


#: Columns of a model row returned by :class:`ModelRows`: the required arrays of the shard schema
#: (:data:`datagen.shards.schema.MODEL_COLUMNS`).
MODEL_COLUMNS = tuple(name for name, c in schema.MODEL_COLUMNS.items() if c.required and c.dtype != "str")


class _ShardDataset(Dataset):
    """Base: an index, the selected rows and a lazy reader."""

    def __init__(self, folder, split="train", skip_unreadable: bool = False, max_open: int = 64,
                 exclude_degraded: bool = False):
        self.folder = Path(folder)
        self.index = BuildIndex(self.folder)
        self.split = split
        self.rows = self.index.select(split, skip_unreadable, exclude_degraded)
        self.reader = ShardReader(self.folder, max_open)

    def _read(self, g: int, columns, select=None) -> dict:
        name, row = self.index.locate(int(g))
        return self.reader.read(name, row, columns, select)

    def __len__(self) -> int:
        return len(self.rows)


class CoordDataset(_ShardDataset):
    """2D-3D net training pairs: one item per (model, input view).

    ``ds[i]`` (``items[i]`` = (global row, input view)) is a dict:

    * ``rgb``: (3, H, W) float32, the input view's sRGB render encoded to [-1, 1]
      (``recon.data.encoding.decode_rgb`` gives the uint8 image back);
    * ``coord``: (3, H, W) float32 object-frame xyz of the visible surface at each pixel
      (normalised units), 0 where ``mask`` is False;
    * ``mask``: (H, W) bool, where ``coord`` is valid (the shard's ``coord_mask``);
    * ``key``: str, the model's key; ``view``: int, the input view.

    With ``encoded=False`` an item holds the stored arrays instead (``rgb`` (H, W, 3) uint8,
    ``coord`` (H, W, 3) float16, ``mask`` (H, W) bool), 2.5x fewer bytes for a DataLoader
    worker to hand over; :func:`encode_batch` turns a batch of them into the tensors above,
    bit for bit (training does it after the batch is on its device).

    The view's camera is the shard's ``in_extrinsic[row, view]`` (world-to-camera, OpenCV
    axes) with intrinsics ``index.K``.

    Args:
        folder: model build folder. split: split name(s) or None for all.
        views: ``"all"`` (every input view), ``"one"`` (input view 0 of each model),
            ``"random"`` (one view per model, drawn once with ``seed``) or an int view.
        seed: seeds ``views="random"``.
        encoded: items as above (True) or as stored (False).
    """

    def __init__(self, folder, split="train", views="all", seed: int = 0, skip_unreadable: bool = False,
                 exclude_degraded: bool = False, encoded: bool = True):
        super().__init__(folder, split, skip_unreadable, exclude_degraded=exclude_degraded)
        self.encoded = bool(encoded)
        shape = self.index.column_shape("rgb")
        if shape is None:
            raise ShardError(f"{self.folder}: no readable shard with an 'rgb' dataset")
        n_views = int(shape[0])
        if views == "all":
            items = [(int(g), v) for g in self.rows for v in range(n_views)]
        elif views == "one":
            items = [(int(g), 0) for g in self.rows]
        elif views == "random":
            rng = np.random.default_rng(seed)
            items = [(int(g), int(v)) for g, v in zip(self.rows, rng.integers(0, n_views, len(self.rows)))]
        elif isinstance(views, (int, np.integer)) and 0 <= views < n_views:
            items = [(int(g), int(views)) for g in self.rows]
        else:
            raise ValueError(f"views must be 'all', 'one', 'random' or a view in 0..{n_views - 1}, got {views!r}")
        self.items = np.asarray(items, dtype=np.int64).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        g, v = (int(x) for x in self.items[i])
        sel = {c: v for c in ("rgb", "coord", "coord_mask")}
        r = self._read(g, ("rgb", "coord", "coord_mask"), sel)
        if self.encoded:
            item = coord_item(r["rgb"], r["coord"], r["coord_mask"])
        else:
            item = {"rgb": torch.from_numpy(r["rgb"]), "coord": torch.from_numpy(r["coord"]),
                    "mask": torch.from_numpy(r["coord_mask"])}
        item.update(key=self.index.keys[g] or "", view=v)
        return item


class Stage2Dataset(_ShardDataset):
    """Completion-net items over a stage-2 folder (one item per stage-2 row).

    ``kind``:

    * ``"mdcn"``: ``input`` (8, 1, H, W) float32, the partial shape's depth in the 8 fixed
      views (``part_depth``) encoded (``(z - 1.4) / 1.2``, -1 where empty); ``target``
      the same of the ground truth (``view_depth``);
    * ``"mtdcn"``: ``input`` / ``target`` (8, 4, H, W) float32, channels r, g, b (the
      texture encoded to [-1, 1], -1 where empty) and depth (encoded as above);
    * ``"views"``: the raw maps, ``part_depth`` / ``view_depth`` (8, H, W) float32 camera z
      (0 where empty), ``part_texture`` / ``view_texture`` (8, H, W, 3) uint8, and
      ``category``;

    each with ``key`` (str) and ``view`` (int, the input view the partial shape was made
    from). The views' cameras are ``index.view_extrinsic`` (8, 4, 4) and ``index.K``.

    With ``encoded=False`` an ``"mdcn"`` / ``"mtdcn"`` item holds the raw maps it is
    encoded from instead of ``input`` / ``target`` (``part_depth``, ``view_depth`` and, for
    mtdcn, ``part_texture``, ``view_texture``, as in ``"views"``), for :func:`encode_batch`.
    """

    KINDS = ("mdcn", "mtdcn", "views")

    def __init__(self, folder, split="train", kind: str = "mdcn", skip_unreadable: bool = False,
                 exclude_degraded: bool = False, encoded: bool = True):
        if kind not in self.KINDS:
            raise ValueError(f"kind must be one of {self.KINDS}, got {kind!r}")
        super().__init__(folder, split, skip_unreadable, exclude_degraded=exclude_degraded)
        self.kind = kind
        self.encoded = bool(encoded) or kind == "views"

    def __getitem__(self, i: int) -> dict:
        g = int(self.rows[i])
        cols = ["part_depth", "view_depth", "view"]
        if self.kind != "mdcn":
            cols += ["part_texture", "view_texture"]
        r = self._read(g, cols)
        key = self.index.keys[g] or ""
        view = int(r["view"])
        if self.kind == "views":
            return {
                "part_depth": torch.from_numpy(r["part_depth"]),
                "part_texture": torch.from_numpy(r["part_texture"]),
                "view_depth": torch.from_numpy(r["view_depth"]),
                "view_texture": torch.from_numpy(r["view_texture"]),
                "key": key, "category": self.index.categories[g] or "", "view": view,
            }
        tex = self.kind == "mtdcn"
        if not self.encoded:
            item = {c: torch.from_numpy(r[c]) for c in cols if c != "view"}
            item.update(key=key, view=view)
            return item
        return {
            "input": encode_views(r["part_depth"], r["part_texture"] if tex else None),
            "target": encode_views(r["view_depth"], r["view_texture"] if tex else None),
            "key": key, "view": view,
        }


class GTViewsDataset(_ShardDataset):
    """Ground truth for evaluation, one item per model: ``depth`` (8, H, W) float32 camera z
    of the 8 fixed views (0 where empty; cameras ``index.view_extrinsic``, ``index.K``),
    ``texture`` (8, H, W, 3) uint8, ``points`` (P, 6) float32 (xyz in the object frame, rgb
    in [0, 1]), ``key``, ``category`` (str)."""

    def __getitem__(self, i: int) -> dict:
        g = int(self.rows[i])
        r = self._read(g, ("view_depth", "view_texture", "points"))
        return {
            "depth": torch.from_numpy(r["view_depth"]),
            "texture": torch.from_numpy(r["view_texture"]),
            "points": torch.from_numpy(r["points"]),
            "key": self.index.keys[g] or "",
            "category": self.index.categories[g] or "",
        }


class ModelRows:
    """Raw numpy rows of a model build, by position within the selected split.

    ``self[i]`` is a dict of the arrays of the shard schema (``rgb`` (Vi, H, W, 3) uint8,
    ``mask`` (Vi, H, W) bool, ``coord`` (Vi, H, W, 3) float16, ``coord_mask``,
    ``in_extrinsic`` (Vi, 4, 4) float32, ``view_depth`` (8, H, W) float32,
    ``view_texture`` (8, H, W, 3) uint8, ``points`` (P, 6) float32) plus ``key``,
    ``category``, ``split``, ``degraded`` (str) and ``row`` (the global row index).
    :meth:`read` reads only some columns.
    """

    def __init__(self, folder, split=None, skip_unreadable: bool = False, exclude_degraded: bool = False):
        self.folder = Path(folder)
        self.index = BuildIndex(self.folder)
        self.rows = self.index.select(split, skip_unreadable, exclude_degraded)
        self.reader = ShardReader(self.folder)

    def __len__(self) -> int:
        return len(self.rows)

    def read(self, i: int, columns=MODEL_COLUMNS) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"{self.folder}: item {i} out of range (0..{len(self) - 1})")
        g = int(self.rows[i])
        name, row = self.index.locate(g)
        out = self.reader.read(name, row, columns)
        out.update(key=self.index.keys[g], category=self.index.categories[g],
                   split=self.index.splits[g], degraded=self.index.degraded[g], row=g)
        return out

    def __getitem__(self, i: int) -> dict:
        return self.read(i)

    @property
    def K(self) -> np.ndarray:
        return self.index.K

    @property
    def view_extrinsic(self) -> np.ndarray:
        return self.index.view_extrinsic

    @property
    def n_views(self) -> int:
        """Input views per model (from the ``rgb`` dataset's shape)."""
        shape = self.index.column_shape("rgb")
        if shape is None:
            raise ShardError(f"{self.folder}: no readable shard with an 'rgb' dataset")
        return int(shape[0])


def make_dataset(kind: str, folder, split="train", views="all", seed: int = 0, **kw) -> Dataset:
    """The dataset of ``kind`` over ``folder`` restricted to ``split``.

    Args:
        kind: ``"coord"`` or ``"gt_views"`` (model build folder); ``"mdcn"``,
            ``"mtdcn"`` or ``"views"`` (stage-2 folder). Items: see the module docstring.
        folder: dataset folder. split: split name, list of names, or None for all.
        views: for ``"coord"``: ``"all"``, ``"one"`` (view 0), ``"random"`` or an int.
        seed: for ``views="random"``.
        kw: ``skip_unreadable`` (drop rows of shards unreadable at indexing time),
            ``exclude_degraded`` (drop models rendered with a default material), and for
            coord, mdcn and mtdcn ``encoded=False`` (items as stored, :func:`encode_batch`).
    """
    if kind == "coord":
        return CoordDataset(folder, split, views, seed, **kw)
    if kind in Stage2Dataset.KINDS:
        return Stage2Dataset(folder, split, kind, **kw)
    if kind == "gt_views":
        return GTViewsDataset(folder, split, **kw)
    raise ValueError(f"unknown dataset kind {kind!r}: expected coord, gt_views, mdcn, mtdcn or views")


def split_counts(folder) -> dict[str, int]:
    """Rows per split of a folder (``None`` counts rows of unreadable shards)."""
    return dict(Counter(BuildIndex(folder).splits))
