"""The in-memory mesh every stage of datagen passes around.

A :class:`Mesh` is a list of :class:`MeshPart`, one per material, each with its
own vertex arrays, so that each material keeps its own texture or colour (the
Mitsuba renderer builds one Mitsuba mesh per part). Coordinates are in the
object frame; after :func:`datagen.mesh.normalise` the bounding box is centred
on the origin with a unit diagonal.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Colour of a part without a material of its own (no MTL, or its MTL file is
#: missing): neutral grey, linear RGB in [0, 1].
DEFAULT_COLOR = (0.7, 0.7, 0.7)


@dataclass
class MeshPart:
    """One material's triangles.

    Attributes:
        vertices: (n, 3) float64 positions.
        faces: (m, 3) int64 vertex indices into ``vertices``.
        uv: (n, 2) float64 texture coordinates in OBJ convention (v = 0 is the
            bottom row of the image), or None.
        vertex_colors: (n, 3) float32 linear-free display colours in [0, 1], or None.
        color: (3,) float32 material base colour in [0, 1] (OBJ ``Kd``).
        texture: (h, w, 3) uint8 image (row 0 is the top, v = 1), or None.
        name: material name, for logs and errors.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    color: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_COLOR, dtype=np.float32))
    texture: np.ndarray | None = None
    name: str = "default"


@dataclass
class Mesh:
    """A model: its parts and where it came from (a path or a generator id).

    ``degraded``: why the model is rendered with a default material instead of
    its own (one line per reason, e.g. a missing MTL file or texture image;
    :func:`datagen.mesh.load_mesh`); empty when it is complete.
    """

    parts: list[MeshPart]
    source: str = ""
    degraded: tuple[str, ...] = ()

    @property
    def n_faces(self) -> int:
        return int(sum(len(p.faces) for p in self.parts))

    @property
    def n_vertices(self) -> int:
        return int(sum(len(p.vertices) for p in self.parts))

    def bounds(self) -> np.ndarray:
        """(2, 3) min and max of the vertices that faces use."""
        used = [p.vertices[np.unique(p.faces)] for p in self.parts if len(p.faces)]
        if not used:
            raise ValueError(f"{self.source}: mesh has no faces")
        v = np.concatenate(used)
        return np.stack([v.min(0), v.max(0)])
