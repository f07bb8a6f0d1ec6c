"""The rows of a dataset folder (``manifest.yaml`` plus ``shard-NNNNN.h5`` files):
:class:`BuildIndex` (a global row index to (shard file, row), and every row's key, category,
split and degraded reason) and :class:`ShardReader` (single rows read through a per-process LRU
of open files, whole chunks decoded by :mod:`recon.data.fastread`). What the datasets of
:mod:`recon.data.datasets` read with; the rules (lazy handles, checksums, unreadable shards)
are in that module's docstring."""

from __future__ import annotations

import bisect
import logging
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np

from datagen.shards import ShardError, check_once, decode_strings, open_shard, read_manifest, shard_index
from recon.data import fastread


log = logging.getLogger(__name__)


_STRINGS = ("key", "category", "split")


class ShardReader:
    """Reads single rows of a folder's shards through a per-process LRU of open files.

    ``read(name, row, columns, select=None)`` returns ``{column: numpy array}`` (the stored
    dtype and the dataset's shape less the row axis, or less the row and view axes for a
    column in ``select``; strings as ``str``). Picklable: open handles are never part of
    the state, and a reader used after a fork drops the handles it inherited and reopens.
    ``rdcc_nbytes``: HDF5's chunk cache per dataset for the reads h5py does (those
    :mod:`recon.data.fastread` does not). Off by default: an item reads each of its chunks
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
        """(dataset ``col`` of the open shard, its :func:`recon.data.fastread.plan`), the dataset's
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
        folder: the folder. manifest: its manifest (:func:`datagen.shards.read_manifest`).
        files: shard file names in manifest order; rows: their row counts;
        offsets: (S + 1,) int64 cumulative rows (``offsets[s]`` is the first global
        index of shard s).
        keys, categories, splits: per global row, ``str`` or None for rows of an
        unreadable shard. degraded: per global row, the reason its model was rendered
        with a default material, ``""`` when it was not (or the shard has no ``degraded``
        dataset: an optional column, e.g. of test fixtures), None for rows of an unreadable shard. errors: shard file name -> message for unreadable shards.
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
