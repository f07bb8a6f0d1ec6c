"""All disk I/O of built datasets: shards, manifests, checksums.

A dataset is a folder: ``manifest.yaml`` plus ``shard-NNNNN.h5`` files, one row
per model (schema in docs/DESIGN.md). A shard is written under a unique
temporary name ``<name>.partial-<random>`` (two writers never share one),
flushed, closed and then renamed, so a file with a final name is always
complete. The manifest is plain YAML (``yaml.safe_dump`` of plain data), written
with :func:`datagen.files.atomic_write` and read with ``yaml.safe_load`` only.

Checksums: besides the whole-file sha256 of the manifest, every shard carries
the attribute ``checksums`` (JSON): a sha256 of every dataset's contents (dtype,
shape and values; strings as UTF-8) and of every other attribute, computed
while it is written. :func:`checksum_problems` recomputes them from an open
shard; :func:`check_once` does so at most once per shard file per process (the
training readers call it lazily, on first use). Shards written before these
checksums existed have no ``checksums`` attribute and stay readable.
"""

from __future__ import annotations

import errno
import hashlib
import json
from concurrent.futures import ThreadPoolExecutor
import logging
import os
import tempfile
import threading
from pathlib import Path

import h5py
import numpy as np
import yaml

from .errors import expected
from .files import TMP_PREFIX, atomic_write, remove_temporaries

log = logging.getLogger(__name__)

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


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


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
                replace: bool = True) -> dict:
    """Write one shard atomically and return ``{"file", "rows", "sha256", "bytes"}``.

    Args:
        path: final file name (``shard-NNNNN.h5``); written under a unique temporary name
            (``<name>.partial-<random>``) then renamed.
        columns: name -> array with the row axis first (all the same length N). String
            columns are lists/arrays of ``str``.
        attrs: file attributes (numbers, strings, arrays).
        compression: "gzip" (the default; HDF5's own deflate filter, level ``compression_level``),
            "lzf" (a filter only h5py bundles; earlier builds used it and stay readable) or None.
            :data:`COMPRESSION` and ``bench/read.py`` say why gzip level 1 with shuffle.
            Array datasets are chunked one row (and, for image stacks, one view) per chunk so
            random access reads what it needs.
        shuffle: HDF5's byte-shuffle filter before the compressor (None: on for gzip, off for lzf).
        replace: replace an existing ``path``. With False (builds, where a task may run
            twice), the file is published only if ``path`` is absent; when it exists with the
            same contents (per-dataset checksums) the new copy is dropped and the existing
            file's info returned, and with other contents ShardError is raised.

    The attribute ``checksums`` (module docstring) is added to ``attrs``.
    """
    path = Path(path)
    n = None
    for name, arr in columns.items():
        m = len(arr)
        if n is None:
            n = m
        elif m != n:
            raise ValueError(f"{path}: column {name!r} has {m} rows, expected {n}")
    n = n or 0
    fd, tmp_name = tempfile.mkstemp(prefix=path.name + PARTIAL_SUFFIX + "-", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        digests, pending = {}, {}
        # the arrays' checksums are computed in a second thread while h5py compresses and writes
        # (hashlib lets other threads run while it hashes a large buffer)
        with ThreadPoolExecutor(1) as hasher, h5py.File(tmp, "w", libver=LIBVER) as f:
            for name, arr in columns.items():
                if _is_string_column(arr):
                    values = list(arr)
                    f.create_dataset(name, data=np.asarray(values, dtype=object), dtype=STRING_DTYPE)
                    digests[name] = _strings_digest(values)
                    continue
                a = np.ascontiguousarray(arr)
                pending[name] = hasher.submit(_array_digest, a.dtype, a.shape, [_raw(a)])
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
                f.create_dataset(name, data=a, **kw)
            digests.update({name: d.result() for name, d in pending.items()})
            for k, v in (attrs or {}).items():
                f.attrs[k] = v
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["rows"] = n
            f.attrs["complete"] = True
            f.attrs[CHECKSUMS_ATTR] = json.dumps({"version": CHECKSUMS_VERSION, "datasets": digests,
                                                  "attrs": _attrs_digests(f)}, sort_keys=True)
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
    finally:
        if tmp.exists():
            tmp.unlink()
    return info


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


# ----------------------------------------------------------------------------
# per-dataset and per-attribute checksums


def _raw(a: np.ndarray) -> np.ndarray:
    """The bytes of a C-contiguous array, without a copy (what ``a.tobytes()`` holds)."""
    return a.reshape(-1).view(np.uint8)


def _array_digest(dtype, shape, blobs) -> str:
    h = hashlib.sha256()
    h.update(f"{np.dtype(dtype).str}{tuple(int(x) for x in shape)}".encode())
    for b in blobs:
        h.update(b)
    return h.hexdigest()


def _as_bytes(v) -> bytes:
    if isinstance(v, bytes):
        return v
    return str(v).encode("utf-8", "surrogateescape")


def _strings_digest(values) -> str:
    h = hashlib.sha256()
    h.update(b"str")
    for v in values:
        b = _as_bytes(v)
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def _value_digest(v) -> str:
    if isinstance(v, (str, bytes)):
        return _strings_digest([v])
    a = np.asarray(v)
    if a.dtype.kind in ("O", "U", "S"):
        return _strings_digest([x for x in a.reshape(-1)])
    return _array_digest(a.dtype, a.shape, [_raw(np.ascontiguousarray(a))])


def _attrs_digests(f) -> dict:
    return {k: _value_digest(f.attrs[k]) for k in sorted(f.attrs) if k != CHECKSUMS_ATTR}


def _dataset_digest(ds) -> str:
    if ds.dtype.kind == "O" or h5py.check_string_dtype(ds.dtype) is not None:
        return _strings_digest(ds[()] if ds.shape else [ds[()]])
    if ds.ndim == 0 or ds.shape[0] == 0:
        return _array_digest(ds.dtype, ds.shape, [_raw(np.ascontiguousarray(ds[()]))])
    return _array_digest(ds.dtype, ds.shape, (_raw(np.ascontiguousarray(ds[i])) for i in range(ds.shape[0])))


def stored_checksums(f) -> dict | None:
    """The ``checksums`` attribute of an open shard (``{"datasets": ..., "attrs": ...}``), None when absent."""
    raw = f.attrs.get(CHECKSUMS_ATTR)
    if raw is None:
        return None
    try:
        data = json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
    except ValueError:
        return {"datasets": {}, "attrs": {}, "broken": True}
    if not isinstance(data, dict):
        return {"datasets": {}, "attrs": {}, "broken": True}
    return data


def checksum_problems(f, path, names=None, soft: list | None = None) -> list[str]:
    """Mismatches between the stored checksums of an open shard and its contents.

    ``names``: the datasets to check (default: all). Attributes are always checked. A shard
    without the ``checksums`` attribute gives no problems (see :func:`stored_checksums`).
    Each problem names the file and the dataset or attribute. Two kinds are problems too,
    or, when ``soft`` is a list, go there instead: a dataset that cannot be read (a chunk
    fails its fletcher32 check or does not decompress; the readers report it per row) and
    a dataset or attribute added after the shard was written (not covered).
    """
    name = Path(path).name
    stored = stored_checksums(f)
    if stored is None:
        return []
    if stored.get("broken"):
        return [f"{name}: attribute {CHECKSUMS_ATTR!r} is not valid JSON"]
    hard = []
    soft = hard if soft is None else soft
    want_ds = stored.get("datasets") or {}
    want_at = stored.get("attrs") or {}
    for k, digest in _attrs_digests(f).items():
        if k not in want_at:
            soft.append(f"{name}: attribute {k!r} is not covered by the stored checksums (added later)")
        elif want_at[k] != digest:
            hard.append(f"{name}: attribute {k!r} does not match its checksum (altered)")
    for k in want_at:
        if k not in f.attrs:
            hard.append(f"{name}: attribute {k!r} is missing (removed after writing)")
    check = list(f.keys()) if names is None else [n for n in names if n in f]
    for k in check:
        if k not in want_ds:
            soft.append(f"{name}: dataset {k!r} is not covered by the stored checksums (added later)")
            continue
        try:
            digest = _dataset_digest(f[k])
        except (OSError, ValueError, KeyError, RuntimeError) as e:
            msg = f"{name}: dataset {k!r} is unreadable ({' '.join(str(e).split())})"
            soft.append(msg)
            continue
        if digest != want_ds[k]:
            hard.append(f"{name}: dataset {k!r} does not match its checksum (altered)")
    if names is None:
        for k in want_ds:
            if k not in f:
                hard.append(f"{name}: dataset {k!r} is missing (removed after writing)")
    return hard


_CHECKED: dict = {}
_CHECKED_LOCK = threading.Lock()


def check_once(f, path, names=None) -> None:
    """Raise ShardError naming the file and dataset when :func:`checksum_problems` finds an
    altered dataset or attribute; each (file version, dataset) is checked at most once per
    process. A shard without checksums is logged once and passes. Unreadable chunks are left
    to the row reads, which name the row (the other rows stay readable); datasets added
    after writing are logged (``verify`` reports them)."""
    path = Path(path)
    try:
        st = path.stat()
        ident = (str(path.resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    except OSError as e:
        raise ShardError(f"{path}: cannot stat ({e})") from e
    wanted = (set(f.keys()) if names is None else set(names)) | {"<attrs>"}
    with _CHECKED_LOCK:
        done = _CHECKED.setdefault(ident, set())
        todo = wanted - done
        first = not done
    if not todo:
        return
    if first and stored_checksums(f) is None:
        log.info("%s: no per-dataset checksums (written before they existed); contents not checked", path)
    soft: list = []
    problems = checksum_problems(f, path, sorted(todo - {"<attrs>"}), soft=soft)
    for p in soft:
        if "not covered" in p:
            log.warning("%s", p)
    if problems:
        raise ShardError(f"{path}: " + problems[0].split(": ", 1)[1]
                         + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))
    with _CHECKED_LOCK:
        _CHECKED[ident] |= todo


def open_shard(path: str | os.PathLike, rdcc_nbytes: int = 8 << 20) -> h5py.File:
    """Open a shard read-only, raising :class:`ShardError` naming the file when it is unreadable."""
    path = Path(path)
    if not path.exists():
        raise ShardError(f"{path}: shard file is missing")
    try:
        f = h5py.File(path, "r", rdcc_nbytes=rdcc_nbytes)
    except (OSError, ValueError) as e:
        raise ShardError(f"{path}: not a readable HDF5 shard ({e})") from e
    if not f.attrs.get("complete", False):
        f.close()
        raise ShardError(f"{path}: shard is not marked complete")
    return f


def read_rows(path: str | os.PathLike, names, rows) -> dict[str, np.ndarray]:
    """Read ``rows`` (sorted or not) of datasets ``names`` from one shard; errors name file and row."""
    rows = np.asarray(rows, dtype=np.int64)
    order = np.argsort(rows)
    out = {}
    with open_shard(path) as f:
        for name in names:
            if name not in f:
                raise ShardError(f"{path}: dataset {name!r} is missing")
            ds = f[name]
            vals = []
            for r in rows[order]:
                try:
                    vals.append(ds[int(r)])
                except (OSError, ValueError, KeyError) as e:
                    raise ShardError(f"{path}: row {int(r)} of {name!r} is unreadable ({e})") from e
            arr = np.empty(len(rows), dtype=object) if ds.dtype.kind == "O" else None
            if arr is not None:
                for i, j in enumerate(order):
                    v = vals[i]
                    arr[j] = v.decode() if isinstance(v, bytes) else v
            else:
                arr = np.empty((len(rows),) + ds.shape[1:], dtype=ds.dtype)
                for i, j in enumerate(order):
                    arr[j] = vals[i]
            out[name] = arr
    return out


def decode_strings(values) -> list[str]:
    return [v.decode() if isinstance(v, bytes) else str(v) for v in values]


def write_manifest(folder: str | os.PathLike, data: dict) -> Path:
    """Write ``manifest.yaml`` atomically with ``yaml.safe_dump`` (plain data only)."""
    folder = Path(folder)
    path = atomic_write(folder / MANIFEST, yaml.safe_dump(data, sort_keys=False, allow_unicode=True))
    _fsync_dir(folder)
    return path


def leftovers(folder: str | os.PathLike) -> list[Path]:
    """Temporary files and folders of killed runs in ``folder``: ``*.partial*`` (shards, render
    folders ``<name>.partial-*``) and :data:`datagen.files.TMP_PREFIX` temporaries."""
    folder = Path(folder)
    found = set(folder.glob("*" + PARTIAL_SUFFIX + "*")) | set(folder.glob(TMP_PREFIX + "*"))
    return sorted(found)


def remove_leftovers(folder: str | os.PathLike) -> list[Path]:
    """Delete :func:`leftovers`: the ``*.partial*`` shards and folders here, the temporaries of
    :func:`datagen.files.remove_temporaries` (only call this while holding the folder's lock)."""
    import shutil

    gone = []
    for p in sorted(Path(folder).glob("*" + PARTIAL_SUFFIX + "*")):
        log.info("removing leftover %s", p)
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
        gone.append(p)
    for p in remove_temporaries(folder):
        log.info("removed leftover %s", p)
        gone.append(p)
    return gone


def load_yaml(path: str | os.PathLike) -> dict:
    """Load a YAML file with ``safe_load``; a Python object tag or bad YAML raises ShardError naming the file."""
    path = Path(path)
    try:
        with open(path, "r", encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except FileNotFoundError as e:
        raise ShardError(f"{path}: file is missing") from e
    except yaml.YAMLError as e:
        raise ShardError(f"{path}: not plain YAML ({str(e).splitlines()[0]})") from e
    except UnicodeDecodeError as e:
        raise ShardError(f"{path}: not UTF-8 text") from e
    if not isinstance(data, dict):
        raise ShardError(f"{path}: expected a mapping at the top level")
    return data


def read_manifest(folder: str | os.PathLike) -> dict:
    """The manifest of a dataset folder (plain data)."""
    data = load_yaml(Path(folder) / MANIFEST)
    if "shards" not in data:
        raise ShardError(f"{Path(folder) / MANIFEST}: has no 'shards' list")
    return data


def shard_index(manifest: dict) -> list[tuple[str, int]]:
    """``[(file name, rows), ...]`` of the manifest's shards in order."""
    return [(s["file"], int(s["rows"])) for s in manifest["shards"]]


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
