"""All disk I/O of built datasets: shards, manifests, checksums.

A dataset is a folder: ``manifest.yaml`` plus ``shard-NNNNN.h5`` files, one row
per model (schema in docs/DESIGN.md). A shard is written under
``<name>.partial``, flushed, closed and then renamed, so a file with a final
name is always complete. The manifest is plain YAML (``yaml.safe_dump`` of
plain data) and is read with ``yaml.safe_load`` only.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import h5py
import numpy as np
import yaml

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
MANIFEST = "manifest.yaml"
PARTIAL_SUFFIX = ".partial"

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
STRING_DTYPE = h5py.string_dtype("utf-8")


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
                compression: str | None = "lzf", compression_level: int = 1) -> dict:
    """Write one shard atomically and return ``{"file", "rows", "sha256", "bytes"}``.

    Args:
        path: final file name (``shard-NNNNN.h5``); written as ``path + ".partial"`` then renamed.
        columns: name -> array with the row axis first (all the same length N). String
            columns are lists/arrays of ``str``.
        attrs: file attributes (numbers, strings, arrays).
        compression: "lzf" (the default: in ``bench/read.py`` it reads faster than gzip-1 with
            shuffle at about 13% more bytes), "gzip" (level ``compression_level``, with shuffle)
            or None.
            Array datasets are chunked one row (and, for image stacks, one view) per chunk so
            random access reads what it needs.
    """
    path = Path(path)
    tmp = path.with_name(path.name + PARTIAL_SUFFIX)
    n = None
    for name, arr in columns.items():
        m = len(arr)
        if n is None:
            n = m
        elif m != n:
            raise ValueError(f"{path}: column {name!r} has {m} rows, expected {n}")
    n = n or 0
    if tmp.exists():
        tmp.unlink()
    try:
        with h5py.File(tmp, "w", libver="latest") as f:
            for name, arr in columns.items():
                if _is_string_column(arr):
                    f.create_dataset(name, data=np.asarray(list(arr), dtype=object), dtype=STRING_DTYPE)
                    continue
                a = np.ascontiguousarray(arr)
                kw = {}
                if a.ndim >= 2 and a.size and compression:
                    # one chunk per row, and per view for (N, V, H, W, ...) image stacks, so that
                    # a training read of one view decompresses that view only
                    kw["chunks"] = (1, 1) + a.shape[2:] if a.ndim >= 4 else (1,) + a.shape[1:]
                    if compression == "gzip":
                        kw.update(compression="gzip", compression_opts=compression_level, shuffle=True)
                    else:
                        kw.update(compression=compression)
                    kw["fletcher32"] = True
                f.create_dataset(name, data=a, **kw)
            for k, v in (attrs or {}).items():
                f.attrs[k] = v
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["rows"] = n
            f.attrs["complete"] = True
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        digest = sha256_file(tmp)
        size = tmp.stat().st_size
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    return {"file": path.name, "rows": int(n), "sha256": digest, "bytes": int(size)}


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
    path = folder / MANIFEST
    tmp = folder / (MANIFEST + PARTIAL_SUFFIX)
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(folder)
    return path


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
