"""Whole-file sha256 and the per-dataset and per-attribute checksums a shard carries in its
``checksums`` attribute (:func:`checksum_problems`, :func:`check_once`)."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import threading
from pathlib import Path

import h5py
import numpy as np

from .schema import CHECKSUMS_ATTR, ShardError

log = logging.getLogger(__package__)


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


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
    without the ``checksums`` attribute is a problem (every shard of this schema has one).
    Each problem names the file and the dataset or attribute. Two kinds are problems too,
    or, when ``soft`` is a list, go there instead: a dataset that cannot be read (a chunk
    fails its fletcher32 check or does not decompress; the readers report it per row) and
    a dataset or attribute added after the shard was written (not covered).
    """
    name = Path(path).name
    stored = stored_checksums(f)
    if stored is None:
        return [f"{name}: attribute {CHECKSUMS_ATTR!r} is missing (removed after writing)"]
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
    process. Unreadable chunks are left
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
    if not todo:
        return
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
