"""Writing shards: :func:`write_shard` (unique temporary name, checksummed, published only
once when asked) and :class:`ShardWriter` (rows in, shards out)."""

from __future__ import annotations

import errno
import json
import logging
import os
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import h5py
import numpy as np

from . import chunks as _chunks
from .checksums import _array_digest, _attrs_digests, _raw, _strings_digest, checksum_problems, sha256_file
from .reader import open_shard
from .schema import (CHECKSUMS_ATTR, CHECKSUMS_VERSION, COMPRESSION, LIBVER, PARTIAL_SUFFIX, SCHEMA_VERSION,
                     STRING_DTYPE, ShardError, shard_name)

log = logging.getLogger(__package__)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _is_string_column(arr) -> bool:
    if isinstance(arr, (list, tuple)):
        return len(arr) == 0 or isinstance(arr[0], str)
    a = np.asarray(arr)
    return a.dtype.kind in ("U", "O", "S")


def write_shard(path: str | os.PathLike, columns: dict[str, np.ndarray], attrs: dict | None = None,
                compression: str | None = COMPRESSION["filter"], compression_level: int = COMPRESSION["level"],
                shuffle: bool | None = None,
                replace: bool = True, encoder: str = "auto") -> dict:
    """Write one shard atomically and return ``{"file", "rows", "sha256", "bytes"}``.

    Args:
        path: final file name (``shard-NNNNN.h5``); written under a unique temporary name
            (``<name>.partial-<random>``) then renamed.
        columns: name -> array with the row axis first (all the same length N). String
            columns are lists/arrays of ``str``.
        attrs: file attributes (numbers, strings, arrays).
        compression: "gzip" (the default; HDF5's own deflate filter, level ``compression_level``),
            "lzf" (a filter only h5py bundles: ``bench/read.py`` compares it; no build writes it)
            or None.
            :data:`COMPRESSION` and ``bench/read.py`` say why gzip level 1 with shuffle.
            Array datasets are chunked one row (and, for image stacks, one view) per chunk so
            random access reads what it needs.
        shuffle: HDF5's byte-shuffle filter before the compressor (None: on for gzip, off for lzf).
        replace: replace an existing ``path``. With False (builds, where a task may run
            twice), the file is published only if ``path`` is absent; when it exists with the
            same contents (per-dataset checksums) the new copy is dropped and the existing
            file's info returned, and with other contents ShardError is raised.
        encoder: who applies the gzip filters to the chunks: "hdf5" (HDF5's pipeline, zlib) or
            "auto" (:mod:`datagen.shards.chunks` when it is available: the same filters, the
            deflate stream from libdeflate, the chunks compressed by as many threads as numba's
            pool of this process has, stored with ``write_direct_chunk``). Either way the
            datasets have the same creation properties (chunks, filters) and read back to the
            same values; only the compressed bytes differ.

    The attribute ``checksums`` (:mod:`datagen.shards`) is added to ``attrs``.
    """
    path = Path(path)
    n = _row_count(path, columns)
    if encoder not in ("auto", "hdf5"):
        raise ValueError(f"{path}: encoder must be 'auto' or 'hdf5', got {encoder!r}")
    fd, tmp_name = tempfile.mkstemp(prefix=path.name + PARTIAL_SUFFIX + "-", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        # the arrays' checksums are computed in a second thread while the chunks are compressed
        # and written (hashlib lets other threads run while it hashes a large buffer)
        direct = encoder == "auto" and compression == "gzip" and _chunks.AVAILABLE
        with ThreadPoolExecutor(1) as hasher, ThreadPoolExecutor(_encode_threads() if direct else 1) as coder, \
                h5py.File(tmp, "w", libver=LIBVER) as f:
            filters = lambda a: _dataset_filters(path, a, compression, compression_level, shuffle)  # noqa: E731
            digests, pending, written = _create_datasets(f, columns, filters, hasher, direct, compression_level)
            _write_chunks(coder, written)
            digests.update({name: d.result() for name, d in pending.items()})
            _write_attrs(f, attrs, n, digests)
        info = _finish(tmp, path, n, replace)
    finally:
        if tmp.exists():
            tmp.unlink()
    return info


def _row_count(path: Path, columns: dict) -> int:
    """The rows N of ``columns`` (ValueError naming a column of another length)."""
    n = None
    for name, arr in columns.items():
        m = len(arr)
        if n is None:
            n = m
        elif m != n:
            raise ValueError(f"{path}: column {name!r} has {m} rows, expected {n}")
    return n or 0


def _dataset_filters(path: Path, a: np.ndarray, compression, compression_level: int, shuffle) -> dict:
    """The ``create_dataset`` chunking and filters of array ``a`` (none for scalars per row)."""
    kw = {}
    if a.ndim >= 2 and a.size and compression:
        # one chunk per row, and per view for (N, V, H, W, ...) image stacks, so that
        # a training read of one view decompresses that view only
        kw["chunks"] = (1, 1) + a.shape[2:] if a.ndim >= 4 else (1,) + a.shape[1:]
        if compression == "gzip":
            kw.update(compression="gzip", compression_opts=compression_level)
        elif compression == "lzf":
            kw.update(compression="lzf")
        else:
            raise ValueError(f"{path}: compression must be 'gzip', 'lzf' or None, got {compression!r}")
        kw["shuffle"] = (compression == "gzip" and COMPRESSION["shuffle"]) if shuffle is None \
            else bool(shuffle)
        kw["fletcher32"] = True
    return kw


def _create_datasets(f, columns: dict, filters, hasher, direct: bool, compression_level: int):
    """Create the datasets of ``columns`` in ``f``: strings and HDF5-encoded arrays written, the
    chunks of the others listed for :func:`_write_chunks`. Returns (digests of the string
    columns, futures of the arrays' digests, [dataset, chunk offset, chunk values, filters, None])."""
    digests, pending, written = {}, {}, []
    for name, arr in columns.items():
        if _is_string_column(arr):
            values = list(arr)
            f.create_dataset(name, data=np.asarray(values, dtype=object), dtype=STRING_DTYPE)
            digests[name] = _strings_digest(values)
            continue
        a = np.ascontiguousarray(arr)
        pending[name] = hasher.submit(_array_digest, a.dtype, a.shape, [_raw(a)])
        kw = filters(a)
        offsets = _chunks.chunk_offsets(a.shape, kw["chunks"]) if direct and "chunks" in kw else None
        if offsets is None:
            f.create_dataset(name, data=a, **kw)
            continue
        ds = f.create_dataset(name, shape=a.shape, dtype=a.dtype, **kw)
        enc = (kw["shuffle"], int(compression_level), True)
        written += [[ds, o, a[tuple(slice(i, i + c) for i, c in zip(o, kw["chunks"]))], enc, None]
                    for o in offsets]
    return digests, pending, written


def _write_chunks(coder, written: list) -> None:
    """Compress the listed chunks on ``coder``'s threads, largest first so that the threads
    finish together, and write them in order."""
    for job in sorted(written, key=lambda j: -j[2].nbytes):
        job[4] = coder.submit(_chunks.encode_chunk, job[2], *job[3])
    for ds, offset, _, _, coded in written:
        ds.id.write_direct_chunk(offset, coded.result())


def _write_attrs(f, attrs: dict | None, n: int, digests: dict) -> None:
    """The file attributes: ``attrs``, the schema version, rows, complete and the checksums."""
    for k, v in (attrs or {}).items():
        f.attrs[k] = v
    f.attrs["schema_version"] = SCHEMA_VERSION
    f.attrs["rows"] = n
    f.attrs["complete"] = True
    f.attrs[CHECKSUMS_ATTR] = json.dumps({"version": CHECKSUMS_VERSION, "datasets": digests,
                                          "attrs": _attrs_digests(f)}, sort_keys=True)


def _finish(tmp: Path, path: Path, n: int, replace: bool) -> dict:
    """Sync the written ``tmp`` and publish it as ``path`` (only if absent unless ``replace``); its info."""
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    digest = sha256_file(tmp)
    size = tmp.stat().st_size
    info = {"file": path.name, "rows": int(n), "sha256": digest, "bytes": int(size)}
    if replace:
        os.replace(tmp, path)
    else:
        info = _publish_once(tmp, path, info)
    _fsync_dir(path.parent)
    return info


def _encode_threads() -> int:
    """Threads that compress a shard's chunks: those of this process's numba pool (all cores
    for a one-model render, the worker's share in a build: :func:`datagen.build.set_worker_threads`)."""
    try:
        import numba

        return max(int(numba.get_num_threads()), 1)
    except Exception:  # pragma: no cover - numba is a dependency
        return 1


def _publish_once(tmp: Path, path: Path, info: dict) -> dict:
    """Give ``tmp`` the name ``path`` only if no file has it (atomic: a hard link fails when
    ``path`` exists). An existing file with the same contents is kept; other contents raise."""
    try:
        os.link(tmp, path)
        return info
    except FileExistsError:
        pass
    except OSError as e:  # a file system without hard links: rename unless the name is taken
        if e.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK):
            raise
        if not path.exists():
            os.replace(tmp, path)  # not atomic against a second writer, the best such a file system allows
            return info
    with open_shard(tmp) as a, open_shard(path) as b:
        same = a.attrs.get(CHECKSUMS_ATTR) == b.attrs.get(CHECKSUMS_ATTR) and not checksum_problems(b, path)
    if not same:
        raise ShardError(f"{path}: another writer published this shard with other contents")
    log.info("%s: already written with the same contents (a task ran twice); keeping it", path)
    return {"file": path.name, "rows": info["rows"], "sha256": sha256_file(path), "bytes": path.stat().st_size}


class ShardWriter:
    """Rows in, shards out: a context manager that writes ``shard-NNNNN.h5`` files of a folder.

    ``add(key, category, split, **arrays)`` buffers one row (arrays without the row axis);
    every ``rows_per_shard`` rows, and when the ``with`` block ends without an exception, the
    buffered rows become the next shard (:func:`write_shard`: atomic, checksummed; numbered
    from ``first_index``). ``dtypes`` (name -> dtype, in the order the datasets are written)
    casts the stacked columns; ``empty_shapes`` (see :func:`stack_rows`) makes a block that
    added no row still write one shard of zero rows. ``attrs`` may be changed until a shard
    is written. ``entries`` lists what :func:`write_shard` returned for each shard. Used by
    the model builds (one shard per task) and by ``recon stage2``.
    """

    def __init__(self, folder, rows_per_shard: int, attrs: dict | None = None, *, dtypes: dict | None = None,
                 empty_shapes: dict | None = None, first_index: int = 0, replace: bool = True):
        self.folder, self.rows_per_shard = Path(folder), max(int(rows_per_shard), 1)
        self.attrs = dict(attrs or {})
        self.dtypes, self.empty_shapes = dtypes, empty_shapes
        self.first_index, self.replace = int(first_index), replace
        self.entries: list[dict] = []
        self._rows: list[dict] = []
        self._names: tuple[list, list, list] = ([], [], [])

    def add(self, key: str, category: str, split: str, **arrays) -> None:
        for column, value in zip(self._names, (key, category, split)):
            column.append(value)
        self._rows.append(arrays)
        if len(self._rows) >= self.rows_per_shard:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as the next shard (nothing when there are none)."""
        if self._rows or (self.empty_shapes is not None and not self.entries):
            cols = stack_rows(self._rows, *self._names, self.empty_shapes)
            if self.dtypes:
                order = ["key", "category", "split", *self.dtypes]
                cols = {k: cols[k] if k not in self.dtypes else np.asarray(cols[k]).astype(self.dtypes[k])
                        for k in order + [k for k in cols if k not in order] if k in cols}
            path = self.folder / shard_name(self.first_index + len(self.entries))
            self.entries.append(write_shard(path, cols, self.attrs, replace=self.replace))
        self._rows, self._names = [], ([], [], [])

    def __enter__(self) -> "ShardWriter":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.flush()


def stack_rows(rows: list[dict], keys: list[str], categories: list[str], splits: list[str],
               empty_shapes: dict | None = None) -> dict[str, np.ndarray]:
    """Columns of a shard from per-model row dicts (arrays without the N axis).

    ``empty_shapes`` (name -> (shape, dtype)) gives the trailing shapes when ``rows`` is empty,
    so that a shard of zero rows still has every dataset with the right shape.
    """
    cols: dict[str, np.ndarray] = {"key": list(keys), "category": list(categories), "split": list(splits)}
    if rows:
        for name in rows[0]:
            cols[name] = np.stack([r[name] for r in rows])
    elif empty_shapes:
        for name, (shape, dtype) in empty_shapes.items():
            cols[name] = np.zeros((0,) + tuple(shape), dtype=dtype)
    return cols
