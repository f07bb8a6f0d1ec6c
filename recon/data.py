"""PyTorch datasets over built dataset folders and stage-2 folders (public API: ``__all__``).

A folder is ``manifest.yaml`` plus ``shard-NNNNN.h5`` files (docs/DESIGN.md
"Shards"; stage-2 folders: docs/ARCHITECTURE.md). :class:`BuildIndex` maps a
global row index to (shard file, row) and knows every row's key, category and
split. The datasets read single rows on demand:

* HDF5 handles are opened lazily, in the process that reads (a DataLoader worker),
  kept in a small LRU, never pickled, and dropped after a fork (pid check), so
  the datasets work with ``DataLoader(num_workers > 0)``.
* Reads of whole chunks (every training read: one (row, view) of an image stack, or
  one row's 8 fixed views) are decoded by :mod:`recon.fastread`: the same values as
  h5py's read in 0.3 to 0.5 of its time (``bench/read.py``); h5py reads everything
  else, and any chunk that path cannot decode, and so reports its fault.
* A missing or corrupt shard raises :class:`datagen.shards.ShardError` naming the
  file and the row when the row is read; rows of other shards stay readable.
  Corrupt includes altered: the per-dataset and per-attribute checksums a shard
  carries (:func:`datagen.shards.check_once`) are checked lazily, once per shard
  and dataset per process: its string columns and attributes when the index is
  built, each other dataset before the first read of one of its rows (so a coord
  training worker checks ``rgb``, ``coord`` and ``coord_mask`` only: what it
  reads). Shards written before these
  checksums existed are read unchecked (logged once). A
  shard whose string columns cannot be read at indexing time is logged; its rows
  keep their place (split unknown, so they pass every split filter and the error
  surfaces on access) unless ``skip_unreadable=True`` drops them.
* Degraded models (rendered with a default material because their MTL file or
  texture image was missing; the shard's ``degraded`` dataset holds the reason,
  empty when fine) are kept by default; ``exclude_degraded=True`` (every dataset
  here and :func:`make_dataset`) drops them. Shards written before that dataset
  existed read as having no degraded rows.

Kinds of :func:`make_dataset` (all tensors; encodings from :mod:`recon.encoding`:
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

import bisect
import logging
import os
from collections import Counter, OrderedDict
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from datagen.shards import (ShardError, check_once, decode_strings, open_shard, read_manifest,
                            shard_index)

from . import encoding, fastread

__all__ = ["BuildIndex", "CoordDataset", "GTViewsDataset", "MODEL_COLUMNS", "ModelRows", "ShardReader",
           "Stage2Dataset", "coord_item", "coord_item_reference", "encode_batch", "encode_views",
           "encode_views_reference", "make_dataset", "split_counts"]

log = logging.getLogger(__name__)

_STRINGS = ("key", "category", "split")
#: Columns of a model row returned by :class:`ModelRows`.
MODEL_COLUMNS = ("rgb", "mask", "coord", "coord_mask", "in_extrinsic", "view_depth", "view_texture", "points")


class ShardReader:
    """Reads single rows of a folder's shards through a per-process LRU of open files.

    ``read(name, row, columns, select=None)`` returns ``{column: numpy array}`` (the stored
    dtype and the dataset's shape less the row axis, or less the row and view axes for a
    column in ``select``; strings as ``str``). Picklable: open handles are never part of
    the state, and a reader used after a fork drops the handles it inherited and reopens.
    ``rdcc_nbytes``: HDF5's chunk cache per dataset for the reads h5py does (those
    :mod:`recon.fastread` does not). Off by default: an item reads each of its chunks
    once, and the files stay open here with their datasets, so a cache would keep what
    was read, up to ``max_open`` x columns x the cache of decompressed chunks per process
    (with h5py's 8 MiB that doubled the demo's training memory: MTDCN 1,662 against
    669 MiB peak).
    """

    def __init__(self, folder, max_open: int = 64, rdcc_nbytes: int = 0):
        self.folder = Path(folder)
        self.max_open = int(max_open)
        self.rdcc_nbytes = int(rdcc_nbytes)
        self._handles: OrderedDict = OrderedDict()  # name -> (file, {column: checked h5py Dataset})
        self._pid = os.getpid()

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_handles"] = OrderedDict()
        state["_pid"] = None
        return state

    def _file(self, name: str):
        """(open file, its dict of checked datasets) of shard ``name``."""
        if self._pid != os.getpid():
            self._handles = OrderedDict()  # inherited from the parent: never reuse
            self._pid = os.getpid()
        entry = self._handles.get(name)
        if entry is not None:
            self._handles.move_to_end(name)
            return entry
        f = open_shard(self.folder / name, rdcc_nbytes=self.rdcc_nbytes)
        try:
            check_once(f, self.folder / name, ())  # the attributes, once per process
        except BaseException:
            f.close()
            raise
        entry = self._handles[name] = (f, {})
        while len(self._handles) > self.max_open:
            _, (old, _) = self._handles.popitem(last=False)
            try:
                old.close()
            except Exception:  # a broken handle must not stop the read
                pass
        return entry

    def _dataset(self, name: str, f, checked: dict, col: str, row: int):
        """(dataset ``col`` of the open shard, its :func:`recon.fastread.plan`), the dataset's
        checksum checked before its first use here."""
        if col not in checked:
            path = self.folder / name
            if col not in f:
                raise ShardError(f"{path}: dataset {col!r} is missing (reading row {row})")
            try:
                check_once(f, path, (col,))  # once per (file, dataset) per process
            except ShardError as e:
                raise ShardError(f"{e} (reading row {row})") from e
            ds = f[col]
            checked[col] = (ds, fastread.plan(ds))
        return checked[col]

    def read(self, name: str, row: int, columns, select=None) -> dict:
        """Row ``row`` of shard ``name``: ``{column: array}`` (strings as ``str``).

        ``select`` optionally maps a column to an extra index applied after the row
        (e.g. ``{"rgb": view}`` reads one input view). Raises ShardError naming the
        file and the row.
        """
        path = self.folder / name
        try:
            f, checked = self._file(name)
        except ShardError as e:
            raise ShardError(f"{e} (reading row {row})") from e
        out = {}
        for col in columns:
            ds, plan = self._dataset(name, f, checked, col, row)
            index = (int(row), select[col]) if select and col in select else (int(row),)
            try:
                val = None
                if plan is not None and all(isinstance(i, (int, np.integer)) for i in index):
                    val = fastread.read(ds, plan, index)  # None: a chunk only h5py can read, or name the fault of
                if val is None:
                    val = ds[index if len(index) > 1 else index[0]]
            except (OSError, ValueError, KeyError, IndexError, RuntimeError) as e:
                raise ShardError(f"{path}: row {row} of {col!r} is unreadable ({e})") from e
            if isinstance(val, bytes):
                val = val.decode()
            out[col] = val
        return out

    def close(self) -> None:
        for f, _ in self._handles.values():
            try:
                f.close()
            except Exception:
                pass
        self._handles.clear()


class BuildIndex:
    """Global row index of a dataset folder.

    Attributes:
        folder: the folder. manifest: its manifest (plain data).
        files: shard file names in manifest order; rows: their row counts;
        offsets: (S + 1,) int64 cumulative rows (``offsets[s]`` is the first global
        index of shard s).
        keys, categories, splits: per global row, ``str`` or None for rows of an
        unreadable shard. degraded: per global row, the reason its model was rendered
        with a default material, ``""`` when it was not (or the shard predates the
        ``degraded`` dataset), None for rows of an unreadable shard. errors: shard file name -> message for unreadable shards.
        attrs: file attributes of the first readable shard (``K``, ``view_extrinsic``,
        ``resolution``, ...). shapes: per shard, dataset name -> shape (readable shards).
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.manifest = read_manifest(self.folder)
        entries = shard_index(self.manifest)
        self.files = [f for f, _ in entries]
        self.rows = [n for _, n in entries]
        self.offsets = np.concatenate([[0], np.cumsum(self.rows, dtype=np.int64)]).astype(np.int64)
        self.keys: list = []
        self.categories: list = []
        self.splits: list = []
        self.degraded: list = []
        self.errors: dict[str, str] = {}
        self.attrs: dict = {}
        self.shapes: list[dict] = []
        for name, n in entries:
            path = self.folder / name
            try:
                with open_shard(path) as f:
                    check_once(f, path, _STRINGS + ("degraded",))  # (the rest on first read of a row)
                    cols = {}
                    for c in _STRINGS:
                        if c not in f:
                            raise ShardError(f"{path}: dataset {c!r} is missing")
                        cols[c] = decode_strings(f[c][()])
                        if len(cols[c]) != n:
                            raise ShardError(f"{path}: {c!r} has {len(cols[c])} rows, the manifest says {n}")
                    cols["degraded"] = decode_strings(f["degraded"][()]) if "degraded" in f else [""] * n
                    if len(cols["degraded"]) != n:
                        raise ShardError(f"{path}: 'degraded' has {len(cols['degraded'])} rows, the manifest says {n}")
                    if not self.attrs:
                        self.attrs = {k: (v.tolist() if isinstance(v, np.ndarray) and v.ndim == 0 else v)
                                      for k, v in f.attrs.items()}
                    self.shapes.append({k: tuple(f[k].shape) for k in f.keys()})
            except (ShardError, OSError, ValueError, KeyError) as e:
                msg = str(e) if isinstance(e, ShardError) else f"{path}: unreadable ({e})"
                log.warning("unreadable shard: %s", msg)
                self.errors[name] = msg
                self.shapes.append({})
                cols = {c: [None] * n for c in _STRINGS + ("degraded",)}
            self.keys += cols["key"]
            self.degraded += cols["degraded"]
            self.categories += cols["category"]
            self.splits += cols["split"]

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def locate(self, i: int) -> tuple[str, int]:
        """Global row index -> (shard file name, row within the shard)."""
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"{self.folder}: row {i} out of range (0..{n - 1})")
        i = int(i) % n
        s = bisect.bisect_right(self.offsets, i) - 1
        return self.files[s], i - int(self.offsets[s])

    def shard_of(self, i: int) -> int:
        return bisect.bisect_right(self.offsets, int(i)) - 1

    def select(self, split=None, skip_unreadable: bool = False, exclude_degraded: bool = False) -> np.ndarray:
        """(M,) int64 global rows whose split is ``split`` (a name, a list of names, or
        None / ``"all"`` for every row). Rows of unreadable shards (split unknown) are
        kept unless ``skip_unreadable``; degraded rows are dropped with ``exclude_degraded``."""
        if split is None or split == "all":
            wanted = None
        else:
            wanted = {split} if isinstance(split, str) else set(split)
        out = []
        for i, s in enumerate(self.splits):
            if exclude_degraded and self.degraded[i]:
                continue
            if s is None:
                if not skip_unreadable:
                    out.append(i)
            elif wanted is None or s in wanted:
                out.append(i)
        return np.asarray(out, dtype=np.int64)

    def column_shape(self, name: str) -> tuple | None:
        """Per-row shape of dataset ``name`` (from the first readable shard holding it)."""
        for sh in self.shapes:
            if name in sh:
                return sh[name][1:]
        return None

    @property
    def K(self) -> np.ndarray:
        if "K" not in self.attrs:
            raise ShardError(f"{self.folder}: no readable shard has the 'K' attribute")
        return np.asarray(self.attrs["K"], dtype=np.float64)

    @property
    def view_extrinsic(self) -> np.ndarray:
        if "view_extrinsic" not in self.attrs:
            raise ShardError(f"{self.folder}: no readable shard has the 'view_extrinsic' attribute")
        return np.asarray(self.attrs["view_extrinsic"], dtype=np.float64)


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
      (``recon.encoding.decode_rgb`` gives the uint8 image back);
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


def coord_item(rgb: np.ndarray, coord: np.ndarray, coord_mask: np.ndarray) -> dict:
    """The tensors of a coord item from one view's stored arrays: (H, W, 3) uint8 ``rgb``,
    (H, W, 3) float16 ``coord``, (H, W) bool ``coord_mask`` (module docstring): ``rgb``
    (3, H, W) float32 encoded, ``coord`` (3, H, W) float32 (0 outside the mask), ``mask``
    (H, W) bool. One compiled pass (:func:`recon.fastread.coord_tensors`) for those dtypes,
    else :func:`coord_item_reference`; both give the same bits."""
    fast = fastread.coord_tensors(rgb, coord, coord_mask)
    if fast is None:
        return coord_item_reference(rgb, coord, coord_mask)
    return dict(zip(("rgb", "coord", "mask"), fast))


def coord_item_reference(rgb: np.ndarray, coord: np.ndarray, coord_mask: np.ndarray) -> dict:
    """:func:`coord_item` through :func:`encode_batch` (any dtypes torch can convert)."""
    batch = {"rgb": torch.as_tensor(np.asarray(rgb))[None], "coord": torch.as_tensor(np.asarray(coord))[None],
             "mask": torch.as_tensor(np.asarray(coord_mask, dtype=bool))[None]}
    return {k: v[0] for k, v in encode_batch("coord", batch).items()}


def encode_views(depth: np.ndarray, texture: np.ndarray | None) -> torch.Tensor:
    """(V, H, W) float32 camera z and optional (V, H, W, 3) uint8 texture -> (V, 1 or 4, H, W)
    float32 encoded (channels r, g, b, depth): one compiled pass
    (:func:`recon.fastread.encode_views_into`) for those dtypes, else
    :func:`encode_views_reference`; both give the same bits."""
    depth = np.asarray(depth)
    if depth.ndim == 3:
        out = torch.empty((depth.shape[0], 1 if texture is None else 4) + depth.shape[1:], dtype=torch.float32)
        if fastread.encode_views_into(depth, texture, out.numpy(), encoding.DEPTH_OFFSET, encoding.DEPTH_SCALE,
                                      encoding.BACKGROUND):
            return out
    return encode_views_reference(depth, texture)


def encode_views_reference(depth: np.ndarray, texture: np.ndarray | None) -> torch.Tensor:
    """:func:`encode_views` through :func:`encode_batch`'s encoding of views."""
    d = torch.as_tensor(np.asarray(depth, dtype=np.float32))[None]
    return _encode_views(d, None if texture is None else torch.as_tensor(np.asarray(texture))[None])[0]


def _encode_views(depth: torch.Tensor, texture: torch.Tensor | None) -> torch.Tensor:
    """(B, V, H, W) camera z and optional (B, V, H, W, 3) texture -> (B, V, 1 or 4, H, W) float32."""
    d = encoding.encode_depth(depth.float())[:, :, None]
    if texture is None:
        return d.contiguous()
    t = encoding.encode_rgb(texture.permute(0, 1, 4, 2, 3))
    return torch.cat([t, d], dim=2).contiguous()


#: what :func:`encode_batch` replaces, per kind
_STORED_KEYS = {"coord": ("rgb",), "mdcn": ("part_depth", "view_depth"),
                "mtdcn": ("part_depth", "view_depth", "part_texture", "view_texture")}


def encode_batch(kind: str, batch: dict) -> dict:
    """A batch of ``encoded=False`` items (:class:`CoordDataset`, :class:`Stage2Dataset`) as the
    batch of the encoded items would be, bit for bit, on the batch's device: coord ``rgb``
    (B, H, W, 3) uint8 -> (B, 3, H, W) float32 in [-1, 1], ``coord`` (B, H, W, 3) -> (B, 3, H, W)
    float32 (0 where ``mask`` is False); mdcn / mtdcn ``part_*`` / ``view_*`` -> ``input`` /
    ``target`` (B, 8, 1 or 4, H, W) float32. Other keys pass through."""
    if kind not in _STORED_KEYS:
        raise ValueError(f"encode_batch: kind must be one of {tuple(_STORED_KEYS)}, got {kind!r}")
    out = {k: v for k, v in batch.items() if k not in _STORED_KEYS[kind]}
    if kind == "coord":
        m = batch["mask"]
        out["rgb"] = encoding.encode_rgb(batch["rgb"].permute(0, 3, 1, 2)).contiguous()
        c = batch["coord"].permute(0, 3, 1, 2).float()
        out["coord"] = torch.where(m[:, None], c, torch.zeros((), dtype=c.dtype, device=c.device)).contiguous()
        out["mask"] = m
        return out
    tex = kind == "mtdcn"
    out["input"] = _encode_views(batch["part_depth"], batch["part_texture"] if tex else None)
    out["target"] = _encode_views(batch["view_depth"], batch["view_texture"] if tex else None)
    return out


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
