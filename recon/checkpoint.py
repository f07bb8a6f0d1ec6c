"""Checkpoints as raw tensors plus a JSON header: nothing is ever unpickled.

File layout (all integers little-endian)::

    magic      8 bytes   b"DPCCKPT1"
    hlen       8 bytes   uint64, length of the header
    header     hlen      UTF-8 JSON: {"format": 1, "data_nbytes": n,
                                      "tensors": {name: {"dtype", "shape", "offset", "nbytes"}},
                                      "meta": {...}}
    data       n bytes   the tensors' raw little-endian bytes, at their offsets
    sha256     32 bytes  digest of everything before it

``load_checkpoint`` checks the magic, the sizes, the digest and the header
before it builds a single tensor, and reads tensors with ``torch.frombuffer``:
a foreign file (a ``torch.save`` pickle, random bytes), a truncated or tampered
file raises :class:`CheckpointError` naming the file and the problem.

The helpers below turn a model ``state_dict``, an optimizer ``state_dict``, a
LambdaLR scheduler and the torch / numpy / Python RNG states into tensors and
JSON meta, and back, so that a resumed run continues exactly.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import random
import struct
import sys
from pathlib import Path

import numpy as np
import torch

from datagen.errors import expected
from datagen.files import atomic_path

log = logging.getLogger(__name__)

MAGIC = b"DPCCKPT1"
FORMAT_VERSION = 1
_DIGEST = 32

_DTYPES: dict[str, torch.dtype] = {
    "float64": torch.float64, "float32": torch.float32, "float16": torch.float16,
    "bfloat16": torch.bfloat16, "int64": torch.int64, "int32": torch.int32,
    "int16": torch.int16, "int8": torch.int8, "uint8": torch.uint8, "bool": torch.bool,
}
_NAMES = {v: k for k, v in _DTYPES.items()}


@expected
class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be used; the message names the file and the problem."""


def _require_little_endian() -> None:
    if sys.byteorder != "little":
        raise CheckpointError("checkpoints are little-endian; this host is big-endian")


def _to_json(obj, where: str = "meta"):
    """Plain JSON value of ``obj``; tuples become ``{"__tuple__": [...]}`` so they round-trip."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, tuple):
        return {"__tuple__": [_to_json(v, where) for v in obj]}
    if isinstance(obj, list):
        return [_to_json(v, where) for v in obj]
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"{where}: dict keys must be str, got {k!r}")
            out[k] = _to_json(v, f"{where}.{k}")
        return out
    if isinstance(obj, torch.Tensor) and obj.numel() == 1 and obj.dim() == 0:
        return obj.item()
    raise TypeError(f"{where}: {type(obj).__name__} is not plain JSON data")


def _from_json(obj):
    if isinstance(obj, list):
        return [_from_json(v) for v in obj]
    if isinstance(obj, dict):
        if set(obj) == {"__tuple__"}:
            return tuple(_from_json(v) for v in obj["__tuple__"])
        return {k: _from_json(v) for k, v in obj.items()}
    return obj


def save_checkpoint(path: str | os.PathLike, tensors: dict[str, torch.Tensor], meta: dict) -> Path:
    """Write ``tensors`` (name -> tensor of any supported dtype, any device) and
    ``meta`` (plain JSON data; tuples are kept as tuples) to ``path`` atomically
    (:func:`datagen.files.atomic_path`: a unique temporary in the same folder, fsync, rename).
    Returns the path."""
    _require_little_endian()
    path = Path(path)
    entries, blobs, offset = {}, [], 0
    for name, t in tensors.items():
        if not isinstance(name, str) or not name:
            raise TypeError(f"save_checkpoint({path}): tensor names must be non-empty str, got {name!r}")
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"save_checkpoint({path}): {name!r} is a {type(t).__name__}, not a tensor")
        if t.dtype not in _NAMES:
            raise TypeError(f"save_checkpoint({path}): {name!r} has unsupported dtype {t.dtype}")
        t = t.detach().to("cpu").contiguous()
        raw = t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b""
        entries[name] = {"dtype": _NAMES[t.dtype], "shape": list(t.shape), "offset": offset, "nbytes": len(raw)}
        blobs.append(raw)
        offset += len(raw)
    header = {"format": FORMAT_VERSION, "data_nbytes": offset, "tensors": entries, "meta": _to_json(meta)}
    hbytes = json.dumps(header, separators=(",", ":")).encode("utf-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256()
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        for chunk in (MAGIC, struct.pack("<Q", len(hbytes)), hbytes, *blobs):
            f.write(chunk)
            digest.update(chunk)
        f.write(digest.digest())
    return path


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict]:
    """Read a file written by :func:`save_checkpoint`: ``(tensors on CPU, meta)``.

    Raises :class:`CheckpointError` for a missing file, wrong magic (not a
    checkpoint of this format, e.g. a pickle), a truncated file, a checksum
    mismatch or a bad header. Never executes code from the file.
    """
    _require_little_endian()
    path = Path(path)
    try:
        buf = path.read_bytes()
    except OSError as e:
        raise CheckpointError(f"{path}: cannot read checkpoint: {e}") from e
    size = len(buf)
    if size < len(MAGIC) or buf[:len(MAGIC)] != MAGIC:
        if buf[:len(MAGIC)] == MAGIC[:size]:
            raise CheckpointError(f"{path}: truncated checkpoint ({size} bytes)")
        pickled = buf[:1] == b"\x80" or buf[:2] == b"PK"
        hint = " (it looks like a pickle / torch.save file, which is not loaded)" if pickled else ""
        raise CheckpointError(f"{path}: not a checkpoint of this format: wrong magic bytes {buf[:8]!r}{hint}")
    fixed = len(MAGIC) + 8
    if size < fixed + _DIGEST:
        raise CheckpointError(f"{path}: truncated checkpoint ({size} bytes)")
    (hlen,) = struct.unpack("<Q", buf[len(MAGIC):fixed])
    if fixed + hlen + _DIGEST > size:
        raise CheckpointError(f"{path}: truncated checkpoint: header of {hlen} bytes does not fit in {size} bytes")
    try:
        header = json.loads(buf[fixed:fixed + hlen].decode("utf-8"))
        data_nbytes = header["data_nbytes"]
        entries = header["tensors"]
        meta = header["meta"]
        fmt = header["format"]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: bad header: {e}") from e
    if not isinstance(data_nbytes, int) or data_nbytes < 0 or not isinstance(entries, dict) \
            or not isinstance(meta, dict):
        raise CheckpointError(f"{path}: bad header: malformed fields")
    if fmt != FORMAT_VERSION:
        raise CheckpointError(f"{path}: unsupported checkpoint format {fmt!r} (this code reads {FORMAT_VERSION})")
    expected = fixed + hlen + data_nbytes + _DIGEST
    if size < expected:
        raise CheckpointError(f"{path}: truncated checkpoint: {size} bytes, header says {expected}")
    if size > expected:
        raise CheckpointError(f"{path}: {size - expected} unexpected trailing bytes after the checksum")
    body = memoryview(buf)[:expected - _DIGEST]
    if hashlib.sha256(body).digest() != buf[expected - _DIGEST:]:
        raise CheckpointError(f"{path}: checksum mismatch: the file is corrupted or was modified")
    start = fixed + hlen
    tensors: dict[str, torch.Tensor] = {}
    for name, e in entries.items():
        try:
            dtype = _DTYPES[e["dtype"]]
            shape = [int(s) for s in e["shape"]]
            off, nb = int(e["offset"]), int(e["nbytes"])
        except (KeyError, TypeError, ValueError) as err:
            raise CheckpointError(f"{path}: bad header entry for tensor {name!r}: {err}") from err
        numel = math.prod(shape)
        if any(s < 0 for s in shape) or nb != numel * torch.empty((), dtype=dtype).element_size() \
                or off < 0 or off + nb > data_nbytes:
            raise CheckpointError(f"{path}: bad header entry for tensor {name!r}: "
                                  f"shape {shape}, dtype {e['dtype']}, offset {off}, nbytes {nb}")
        if numel == 0:
            tensors[name] = torch.empty(shape, dtype=dtype)
            continue
        raw = torch.frombuffer(bytearray(buf[start + off:start + off + nb]), dtype=torch.uint8)
        tensors[name] = raw.view(dtype).reshape(shape)
    return tensors, _from_json(meta)


# --- model / optimizer / scheduler / RNG helpers ---------------------------------------------

def state_dict_to_tensors(state_dict: dict, prefix: str = "model.") -> dict[str, torch.Tensor]:
    """A module ``state_dict`` (name -> tensor) as checkpoint tensors under ``prefix``."""
    return {prefix + k: v for k, v in state_dict.items()}


def tensors_to_state_dict(tensors: dict[str, torch.Tensor], prefix: str = "model.") -> dict:
    """The inverse of :func:`state_dict_to_tensors`: the entries under ``prefix``, prefix removed."""
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}


def optimizer_to_tensors(opt_state: dict, prefix: str = "optim.") -> tuple[dict[str, torch.Tensor], dict]:
    """An optimizer ``state_dict`` (Adam and the like) as ``(tensors, meta)``.

    Per-parameter state tensors go to ``tensors`` as ``{prefix}state.{param}.{key}``;
    non-tensor per-parameter values and ``param_groups`` go to the JSON meta.
    """
    tensors, scalars = {}, {}
    for pid, st in opt_state["state"].items():
        for key, val in st.items():
            if isinstance(val, torch.Tensor):
                tensors[f"{prefix}state.{int(pid)}.{key}"] = val
            else:
                scalars.setdefault(str(int(pid)), {})[key] = val
    meta = {"param_groups": _to_json(opt_state["param_groups"], "param_groups"),
            "scalars": _to_json(scalars, "scalars"),
            "state_ids": [int(p) for p in opt_state["state"]]}
    return tensors, meta


def tensors_to_optimizer(tensors: dict[str, torch.Tensor], meta: dict, prefix: str = "optim.") -> dict:
    """The inverse of :func:`optimizer_to_tensors`: an optimizer ``state_dict``."""
    state: dict[int, dict] = {int(p): {} for p in meta["state_ids"]}
    head = prefix + "state."
    for name, t in tensors.items():
        if name.startswith(head):
            pid, key = name[len(head):].split(".", 1)
            state[int(pid)][key] = t
    for pid, vals in meta["scalars"].items():
        state[int(pid)].update(vals)
    return {"state": state, "param_groups": _from_json(meta["param_groups"])}


def scheduler_state(scheduler) -> dict:
    """A LR scheduler's ``state_dict`` as plain data (function lambdas are not stored)."""
    sd = dict(scheduler.state_dict())
    if "lr_lambdas" in sd:
        sd["lr_lambdas"] = [None] * len(sd["lr_lambdas"])
    return _to_json(sd, "scheduler")


def rng_state(include_cuda: bool = True) -> tuple[dict[str, torch.Tensor], dict]:
    """The torch (CPU and CUDA) RNG states as uint8 tensors, and the numpy and
    Python RNG states as JSON lists of ints, for :func:`set_rng_state`."""
    tensors = {"rng.torch": torch.get_rng_state()}
    if include_cuda and torch.cuda.is_available():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            tensors[f"rng.cuda.{i}"] = s
    name, keys, pos, has_gauss, cached = np.random.get_state()
    version, pstate, gauss_next = random.getstate()
    meta = {"numpy": [name, [int(k) for k in keys], int(pos), int(has_gauss), float(cached)],
            "python": [int(version), [int(v) for v in pstate], gauss_next]}
    return tensors, meta


def set_rng_state(tensors: dict[str, torch.Tensor], meta: dict) -> None:
    """Restore the states saved by :func:`rng_state`."""
    torch.set_rng_state(tensors["rng.torch"].to(torch.uint8))
    if torch.cuda.is_available():
        cuda = [tensors[f"rng.cuda.{i}"] for i in range(torch.cuda.device_count()) if f"rng.cuda.{i}" in tensors]
        if cuda:
            torch.cuda.set_rng_state_all(cuda)
    name, keys, pos, has_gauss, cached = meta["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
    version, pstate, gauss_next = meta["python"]
    random.setstate((version, tuple(pstate), gauss_next))
