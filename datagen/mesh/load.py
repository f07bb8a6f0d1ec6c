"""The entry points: :func:`load_mesh` checks the path and hands the file to the reader of its
format; :func:`prepare_mesh` is load, validate and normalise in one call."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from common import limits
from .meshdata import Mesh

from .errors import MeshError, _capped, _one_line, display_path
from .formats import _load_with_trimesh
from .normalisation import normalise
from .obj import _load_obj
from .validate import _clean_mesh, validate_mesh

log = logging.getLogger(__package__)

#: Default limit on the number of triangles of a model (the cap in force: :func:`common.limits.max_faces`).
MAX_FACES = limits.FACES.default
#: Default largest texture, in pixels (the cap in force: :func:`common.limits.max_image_pixels`).
MAX_TEXTURE_PIXELS = limits.IMAGE_PIXELS.default

SUPPORTED_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")


def load_mesh(path, *, root=None, max_faces: int | None = None, strict_materials: bool = False) -> Mesh:
    """Load a mesh file into a :class:`Mesh`, one part per material.

    Args:
        path: the mesh file (str, bytes or PathLike); format from its suffix
            (``.obj .ply .off .stl .glb .gltf``, case-insensitive).
        root: folder the model may read from (textures, MTL, glTF buffers);
            default: the mesh file's folder. ShapeNetCore v2 passes
            ``<synset>/<id>`` because its MTL refers to ``../images/``.
        max_faces: refuse models with more triangles than this (after
            triangulating polygons and expanding glTF instances); default the
            cap of :mod:`common.limits` (``DENSEPC_MAX_FACES``). File size and
            texture pixels are capped there too, before anything is decoded.
        strict_materials: refuse a model whose MTL file or texture image is
            missing instead of loading it with the default material.

    Returns:
        Mesh in the file's own frame and units (not normalised). Parts keep
        only the vertices their faces use; degenerate faces are dropped (count
        logged). Vertices (n, 3) float64, faces (m, 3) int64, uv (n, 2)
        float64 OBJ convention or None, vertex_colors (n, 3) float32 or None,
        color (3,) float32, texture (h, w, 3) uint8 or None; ``degraded``
        lists the missing material files (:mod:`datagen.mesh`).

    Raises:
        MeshError: for every bad input (missing/empty/unparseable file, no
            faces, non-finite vertices, out-of-range indices, zero total area,
            too many faces, texture outside ``root``, undecodable texture;
            with ``strict_materials`` a missing MTL file or texture).
    """
    fpath = Path(os.fsdecode(os.fspath(path)))
    if not fpath.exists():
        raise MeshError(fpath, "no such file")
    if not fpath.is_file():
        raise MeshError(fpath, "not a regular file")
    size = _capped(fpath, limits.check_file_bytes, fpath)
    if size == 0:
        raise MeshError(fpath, "empty file (0 bytes)")
    suffix = fpath.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise MeshError(fpath, f"unsupported format {suffix or '(no suffix)'!r}; expected one of {SUPPORTED_SUFFIXES}")
    root_path = Path(os.fsdecode(os.fspath(root))) if root is not None else fpath.parent
    try:
        root_resolved = root_path.resolve(strict=True)
    except OSError as e:
        raise MeshError(fpath, f"model root folder {display_path(root_path)} is not usable: {_one_line(e)}") from None
    if max_faces is None:
        max_faces = _capped(fpath, limits.max_faces)
    if max_faces <= 0:
        raise ValueError(f"max_faces must be positive, got {max_faces}")

    degraded: list[str] = []
    if suffix == ".obj":
        parts = _load_obj(fpath, root_resolved, max_faces, size, degraded)
    else:
        parts = _load_with_trimesh(fpath, suffix, root_resolved, max_faces, size, degraded)
    degraded = list(dict.fromkeys(degraded))
    if degraded and strict_materials:
        raise MeshError(fpath, "; ".join(degraded) + " (strict materials)")
    for reason in degraded:
        log.warning("%s: %s; rendering with the default material", display_path(fpath), reason)
    mesh = Mesh(parts=parts, source=os.fsdecode(os.fspath(fpath)), degraded=tuple(degraded))
    return _clean_mesh(mesh, max_faces)


def prepare_mesh(path, **kw) -> Mesh:
    """``normalise(validate_mesh(load_mesh(path, **kw)))``: the mesh every stage uses."""
    mesh = load_mesh(path, **kw)
    return normalise(validate_mesh(mesh, max_faces=kw.get("max_faces")))
