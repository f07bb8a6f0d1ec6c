"""Reading shards: :func:`open_shard` (read-only, errors name the file), :func:`read_rows`."""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from .schema import ShardError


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
