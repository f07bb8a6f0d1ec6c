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
:data:`~datagen.meshdata.DEFAULT_COLOR` (neutral grey 0.7) when there is none;
every material of a missing MTL file takes the grey. ``strict_materials=True``
refuses such a model instead. A texture that exists but is not a decodable
image, or lies outside ``root``, is refused either way.

Frames: all coordinates are in the object frame; :func:`normalise` centres the
bounding box of the vertices that faces use on the origin and scales its
diagonal to 1 (docs/DESIGN.md, "Frames and units").

Modules, in the order a file goes through them:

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
"""

from __future__ import annotations

from datagen.meshdata import DEFAULT_COLOR, Mesh, MeshPart

from .errors import MeshError, display_path
from .load import MAX_FACES, MAX_TEXTURE_PIXELS, SUPPORTED_SUFFIXES, load_mesh, prepare_mesh
from .normalisation import normalise
from .sampling import _interp, sample_points, sample_surface, sample_texture  # noqa: F401 (_interp: its tests)
from .validate import validate_mesh

__all__ = [
    "DEFAULT_COLOR",
    "MAX_FACES",
    "MAX_TEXTURE_PIXELS",
    "SUPPORTED_SUFFIXES",
    "Mesh",
    "MeshError",
    "MeshPart",
    "display_path",
    "load_mesh",
    "normalise",
    "prepare_mesh",
    "sample_points",
    "sample_surface",
    "sample_texture",
    "validate_mesh",
]
