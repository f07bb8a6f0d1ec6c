"""Mesh loading, validation, normalisation and coloured surface sampling.

Formats: OBJ (+ MTL: one :class:`MeshPart` per ``usemtl`` material, ``map_Kd``
textures and ``Kd`` colours kept per material), PLY (vertex or face colours,
optional texture), OFF, STL, GLB / glTF (``baseColorTexture``,
``baseColorFactor``, vertex colours; scene node transforms applied).
OBJ is read by a small vectorised numpy parser (ShapeNet files have many
groups, unused ``vt``, faces with and without ``vt``, negative indices and
polygons); where its token counts disagree, a line-by-line pass decides (it
names a bad line, or its values are used). It is kept over trimesh's OBJ reader
because that is not faster (1.2M textured faces in 4 materials, 89 MB: 2.7 to
3.3 s here with validation, trimesh 2.7 to 3.0 s without), it reads
tab-separated lines as nothing and refuses ``#`` comments after a face, and
its MTL and image look-ups would need our confinement wrapped around them. The other formats go through trimesh.

Every bad input raises :class:`MeshError` naming the file and the problem.
Texture files are confined to a ``root`` folder (default: the mesh file's
folder): a texture path that resolves, after symlinks, outside it is refused
before it is opened.

Missing materials (common in real ShapeNet copies): a missing MTL file or
texture image does not refuse the model. It loads with a default material and
``Mesh.degraded`` says why, one line per missing file: a part whose texture is
missing takes its material's ``Kd`` (glTF: ``baseColorFactor``), or
:data:`~datagen.mesh.meshdata.DEFAULT_COLOR` (neutral grey 0.7) when there is none;
every material of a missing MTL file takes the grey. ``strict_materials=True``
refuses such a model instead. A texture that exists but is not a decodable
image, or lies outside ``root``, is refused either way.

Frames: all coordinates are in the object frame; :func:`normalise` centres the
bounding box of the vertices that faces use on the origin and scales its
diagonal to 1 (docs/DESIGN.md, "Frames and units").

Modules, in the order a file goes through them (after ``meshdata``: :class:`Mesh`,
:class:`MeshPart`, :data:`DEFAULT_COLOR`, the plain data every stage passes around):

* ``load``: :func:`load_mesh` (checks the path, picks the reader by suffix) and
  :func:`prepare_mesh`;
* ``obj`` (lines, materials and parts of an OBJ file) over ``obj_parse``
  (the vectorised number parsing of ``v``, ``vt`` and ``f`` lines);
* ``materials``: MTL files and texture images; ``confine``: every file a model
  names must resolve inside its root folder;
* ``headers`` (cheap header checks of PLY, OFF, STL, GLB and glTF before any
  geometry is read) and ``formats`` (those formats through trimesh);
* ``validate``: :func:`validate_mesh`, shared by all formats;
* ``normalisation``: :func:`normalise`;
* ``sampling``: :func:`sample_surface`, :func:`sample_points`,
  :func:`sample_texture` (with the optional compiled kernels);
* ``errors``: :class:`MeshError` and :func:`display_path`.

The names below are imported from their modules on first use, so that importing
``datagen.mesh.meshdata`` (the renderer and the procedural shapes do) does not
load the readers, trimesh or the compiled kernels.
"""

from __future__ import annotations

import importlib

#: name -> the module of this package that defines it
_WHERE = {
    "DEFAULT_COLOR": "meshdata", "Mesh": "meshdata", "MeshPart": "meshdata",
    "MeshError": "errors", "display_path": "errors",
    "MAX_FACES": "load", "MAX_TEXTURE_PIXELS": "load", "SUPPORTED_SUFFIXES": "load", "load_mesh": "load",
    "prepare_mesh": "load",
    "normalise": "normalisation",
    "_interp": "sampling", "sample_points": "sampling", "sample_surface": "sampling", "sample_texture": "sampling",
    "validate_mesh": "validate",
}

__all__ = sorted(k for k in _WHERE if not k.startswith("_"))


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
