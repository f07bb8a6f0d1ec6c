"""Materials: OBJ material libraries (MTL ``Kd`` and ``map_Kd``) and texture images, decoded
under the pixel cap of :mod:`common.limits`."""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path

import numpy as np

from common import limits
from common.errors import InputError

from .confine import _resolve_confined
from .errors import MeshError, _one_line, display_path

log = logging.getLogger(__package__)


def _open_image(path: Path):
    """Decode an image file under the pixel cap (kept separate so tests can watch what is opened)."""
    return limits.open_image(path, "texture")


def _read_texture(mesh_path: Path, tex_path: Path, cache: dict) -> np.ndarray:
    if tex_path in cache:
        return cache[tex_path]
    with _as_mesh_error(mesh_path, f"texture {display_path(tex_path)}"):
        with _open_image(tex_path) as im:
            arr = _pil_to_rgb(im)
    cache[tex_path] = arr
    return arr


@contextlib.contextmanager
def _as_mesh_error(mesh_path, shown: str):
    """Within: a cap refusal of :mod:`common.limits` or any image decoding error becomes a
    MeshError naming the mesh and ``shown`` (the texture)."""
    try:
        yield
    except MeshError:
        raise
    except InputError as e:
        raise MeshError(mesh_path, f"{shown}: {e.problem}") from None
    except Exception as e:  # PIL raises many types for bad data
        raise MeshError(mesh_path, f"{shown} is not a decodable image ({_one_line(e)})") from None


def _pil_to_rgb(im) -> np.ndarray:
    """(h, w, 3) uint8 from a PIL image of any mode (alpha dropped, 16-bit scaled)."""
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        a = np.asarray(im, dtype=np.float64)
        peak = 65535.0 if a.max() > 255 else 255.0
        g = np.clip(a / peak * 255.0 + 0.5, 0, 255).astype(np.uint8)
        arr = np.repeat(g[:, :, None], 3, axis=2)
    else:
        arr = np.asarray(im.convert("RGB"), dtype=np.uint8)
    if arr.ndim != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"decoded image has shape {arr.shape}")
    return np.ascontiguousarray(arr)


def _parse_map_args(rest: str) -> str:
    """The file name of a ``map_Kd`` statement, skipping its options."""
    toks = rest.split()
    n_args = {"-blendu": 1, "-blendv": 1, "-cc": 1, "-clamp": 1, "-texres": 1, "-bm": 1, "-boost": 1,
              "-imfchan": 1, "-type": 1, "-mm": 2, "-o": 3, "-s": 3, "-t": 3}
    i = 0
    while i < len(toks) and toks[i].startswith("-") and toks[i] in n_args:
        opt = toks[i]
        i += 1
        if opt in ("-o", "-s", "-t"):
            # 1 to 3 numbers
            taken = 0
            while taken < 3 and i < len(toks) and _is_number(toks[i]):
                i += 1
                taken += 1
        else:
            i += n_args[opt]
    return " ".join(toks[i:])


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _read_mtllibs(path: Path, libs: list[str], root: Path, degraded: list) -> dict:
    """Materials of all ``mtllib`` files: name -> {"Kd": (3,) or None, "map_Kd": Path or None,
    "missing": why its texture is missing, or None}. A missing MTL file is appended to ``degraded``."""
    materials: dict = {}
    for lib in libs:
        if not lib:
            continue
        mtl = _resolve_confined(path, path.parent, lib, root, "material library", degraded)
        if mtl is None:
            continue
        try:
            text = os.fsdecode(mtl.read_bytes())
        except OSError as e:
            raise MeshError(path, f"cannot read material library {lib!r}: {_one_line(e)}") from None
        if "\x00" in text:
            raise MeshError(path, f"material library {lib!r} is binary data, not an MTL file")
        cur = None
        for ln in text.replace("\r", "\n").split("\n"):
            ln = ln.split("#", 1)[0].strip()
            if not ln:
                continue
            key, _, rest = ln.partition(" ")
            rest = rest.strip()
            if key == "newmtl":
                cur = {"Kd": None, "map_Kd": None, "map_name": None, "missing": None}
                materials[rest or "default"] = cur
            elif cur is None:
                continue
            elif key == "Kd":
                try:
                    kd = [float(x) for x in rest.split()[:3]]
                except ValueError:
                    kd = []
                if len(kd) == 1:
                    kd = kd * 3
                if len(kd) == 3 and all(np.isfinite(kd)):
                    cur["Kd"] = np.clip(np.asarray(kd, dtype=np.float32), 0.0, 1.0)
                else:
                    log.warning("%s: ignoring malformed Kd %r in %s", display_path(path), rest, display_path(mtl))
            elif key.lower() == "map_kd":
                name = _parse_map_args(rest)
                if name:
                    # Confinement is checked for every texture, used or not,
                    # before anything is opened.
                    cur["map_name"] = name
                    missing: list = []
                    cur["map_Kd"] = _resolve_confined(path, mtl.parent, name, root, "texture", missing)
                    cur["missing"] = missing[0] if missing else None
    return materials
