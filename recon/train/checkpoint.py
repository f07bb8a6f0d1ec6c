"""Checkpoints as safetensors files: nothing is ever unpickled.

A checkpoint is a plain `safetensors <https://huggingface.co/docs/safetensors>`_ file
(readable by ``safetensors.safe_open`` and every tool that reads the format). Its
``__metadata__`` holds three strings::

    "format"  "densepc-checkpoint/2"
    "meta"    the JSON meta (plain data; tuples kept as {"__tuple__": [...]})
    "sha256"  hex digest of the content: the format, the meta, each tensor's name,
              dtype and shape, and its bytes (see :func:`_digest`)

``load_checkpoint`` reads the header first (its size, JSON, format tag and the span
of the data it describes are checked before any tensor is made), memory-maps the
tensors with ``safetensors.safe_open`` and checks the digest over what it read: a
foreign file (a ``torch.save`` pickle, random bytes, a safetensors file of another
program), a checkpoint of the first densepc format, a truncated or tampered file
raises :class:`CheckpointError` naming the file and the problem.

The helpers below turn a model ``state_dict``, an optimizer ``state_dict``, a
LambdaLR scheduler and the torch / numpy / Python RNG states into tensors and
JSON meta, and back, so that a resumed run continues exactly.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import random
import struct
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from common.errors import expected
from common.files import atomic_path

from common.plain import to_plain, untag_tuples

log = logging.getLogger(__name__)

FORMAT = "densepc-checkpoint/2"
#: first bytes of a checkpoint of the first densepc format (a custom layout, no longer read)
OLD_MAGIC = b"DPCCKPT1"
#: the largest header safetensors reads (its own limit)
_MAX_HEADER = 100_000_000

_DTYPES: dict[str, torch.dtype] = {
    "float64": torch.float64, "float32": torch.float32, "float16": torch.float16,
    "bfloat16": torch.bfloat16, "int64": torch.int64, "int32": torch.int32,
    "int16": torch.int16, "int8": torch.int8, "uint8": torch.uint8, "bool": torch.bool,
}
_NAMES = {v: k for k, v in _DTYPES.items()}


@expected
class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be used; the message names the file and the problem."""


def _to_json(obj, where: str = "meta"):
    """Plain JSON value of ``obj`` (:func:`common.plain.to_plain`: anything else is refused);
    tuples become ``{"__tuple__": [...]}`` so they round-trip (:func:`common.plain.untag_tuples`)."""
    return to_plain(obj, tuples="tag", where=where)


def _digest(meta_json: str, tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 (hex) of the format, the meta text, every tensor's name, dtype and shape
    (in name order), then the tensors' bytes in the same order."""
    names = sorted(tensors)
    table = {n: [_NAMES[tensors[n].dtype], list(tensors[n].shape)] for n in names}
    h = hashlib.sha256(json.dumps({"format": FORMAT, "meta": meta_json, "tensors": table},
                                  sort_keys=True, separators=(",", ":")).encode("utf-8"))
    for n in names:
        t = tensors[n]
        if t.numel():
            h.update(t.reshape(-1).view(torch.uint8).numpy())
    return h.hexdigest()


def save_checkpoint(path: str | os.PathLike, tensors: dict[str, torch.Tensor], meta: dict) -> Path:
    """Write ``tensors`` (name -> tensor of any supported dtype, any device) and
    ``meta`` (plain JSON data; tuples are kept as tuples) to ``path`` atomically
    (:func:`common.files.atomic_path`: a unique temporary in the same folder, fsync, rename).
    Returns the path."""
    path = Path(path)
    flat: dict[str, torch.Tensor] = {}
    storages: set[int] = set()
    for name, t in tensors.items():
        if not isinstance(name, str) or not name or name == "__metadata__":
            raise TypeError(f"save_checkpoint({path}): tensor names must be non-empty str, got {name!r}")
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"save_checkpoint({path}): {name!r} is a {type(t).__name__}, not a tensor")
        if t.dtype not in _NAMES:
            raise TypeError(f"save_checkpoint({path}): {name!r} has unsupported dtype {t.dtype}")
        t = t.detach().to("cpu").contiguous()
        if t.numel():
            ptr = t.untyped_storage().data_ptr()
            if ptr in storages:  # safetensors stores each storage once: give a shared one its own copy
                t = t.clone()
            storages.add(t.untyped_storage().data_ptr())
        flat[name] = t
    meta_json = json.dumps(_to_json(meta), separators=(",", ":"))
    metadata = {"format": FORMAT, "meta": meta_json, "sha256": _digest(meta_json, flat)}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        save_file(flat, tmp, metadata=metadata)
    return path


def _read_header(path: Path) -> tuple[dict, int]:
    """The checked JSON header of a checkpoint file, and the file size."""
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(8)
            if head == OLD_MAGIC:
                raise CheckpointError(f"{path}: a checkpoint of the first densepc format ({OLD_MAGIC.decode()}), "
                                      "which is no longer read; train the run again (train --no-resume starts its folder over)")
            # a checkpoint's header length may start with 0x80 or 'PK' too: the file is taken for a pickle
            # or zip only when its first 8 bytes are no header length that fits the file
            (hlen,) = struct.unpack("<Q", head) if len(head) == 8 else (None,)
            if (hlen is None or hlen > _MAX_HEADER or 8 + hlen > size) and (
                    head[:1] == b"\x80" or head[:2] == b"PK"):
                raise CheckpointError(f"{path}: not a checkpoint of this format: the magic bytes {head[:2]!r} "
                                      "of a pickle / torch.save file, which is not loaded")
            if hlen is None:
                raise CheckpointError(f"{path}: truncated checkpoint ({size} bytes)")
            if hlen > _MAX_HEADER:
                raise CheckpointError(f"{path}: not a checkpoint of this format (not a safetensors file: "
                                      f"first bytes {head!r})")
            if 8 + hlen > size:
                raise CheckpointError(f"{path}: truncated checkpoint: header of {hlen} bytes does not fit "
                                      f"in {size} bytes")
            raw = f.read(hlen)
    except OSError as e:
        raise CheckpointError(f"{path}: cannot read checkpoint: {e}") from e
    try:
        header = json.loads(raw.decode("utf-8"))
        info = header["__metadata__"]
        fmt = info.get("format")
        ends = [int(e["data_offsets"][1]) for k, e in header.items() if k != "__metadata__"]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, AttributeError, ValueError,
            IndexError) as e:
        raise CheckpointError(f"{path}: bad header: {type(e).__name__}: {e}") from e
    if fmt != FORMAT:
        raise CheckpointError(f"{path}: not a checkpoint of this format (a safetensors file with format "
                              f"{fmt!r}, this code reads {FORMAT!r})")
    want = 8 + hlen + max(ends, default=0)
    if size < want:
        raise CheckpointError(f"{path}: truncated checkpoint: {size} bytes, header says {want}")
    if size > want:
        raise CheckpointError(f"{path}: {size - want} unexpected trailing bytes after the tensor data")
    return info, size


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict]:
    """Read a file written by :func:`save_checkpoint`: ``(tensors on CPU, meta)``.

    Raises :class:`CheckpointError` for a missing file, a file that is not a
    safetensors checkpoint of this format (e.g. a pickle, or the first densepc
    format), a truncated file, a bad header or a digest mismatch. Never executes
    code from the file.
    """
    path = Path(path)
    info, _ = _read_header(path)
    try:
        with safe_open(path, framework="pt", device="cpu") as f:
            tensors = {name: f.get_tensor(name) for name in f.keys()}
    except (SafetensorError, OSError, RuntimeError, ValueError) as e:
        raise CheckpointError(f"{path}: bad header: {' '.join(str(e).split())}") from e
    for name, t in tensors.items():
        if t.dtype not in _NAMES:
            raise CheckpointError(f"{path}: tensor {name!r} has unsupported dtype {t.dtype}")
    meta_json = info.get("meta")
    if not isinstance(meta_json, str) or _digest(meta_json, tensors) != info.get("sha256"):
        raise CheckpointError(f"{path}: checksum mismatch: the file is corrupted or was modified")
    try:
        meta = json.loads(meta_json)
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{path}: bad header: meta is not JSON: {e}") from e
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: bad header: meta is not a JSON object")
    return tensors, untag_tuples(meta)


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
    return {"state": state, "param_groups": untag_tuples(meta["param_groups"])}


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
