"""The built-in procedural shape library: coloured, partly textured parametric families.

Each of the 19 categories of the paper (13 seen ShapeNet training categories and
6 unseen ones) is a parametric family built from the closed primitives of
:mod:`datagen.procedural.primitives`. A shape is a deterministic function of
``(category, index, seed)``. The object frame is ShapeNet's: y up, the front of
the object facing -z; units are roughly metres of a unit-sized object (the
pipeline normalises). Every part of a shape is one material (a
:class:`~datagen.mesh.meshdata.MeshPart`): a plain ``color``, per-vertex colours
(gradients, one colour per piece) or a generated texture (wood grain, stripes,
checks, fabric weave, screen images) with UVs in OBJ convention.

``python -m datagen.procedural --sheet OUT.png`` writes a contact sheet.

Modules:

* ``library``: the categories, :func:`make_shape`, :func:`shape_seed`, :func:`describe`;
* the families by group: ``furniture`` (chair, table, sofa, bench, cabinet, bed,
  bookshelf), ``devices`` (display, loudspeaker, telephone, laptop, lamp),
  ``vehicles`` (airplane, car, vessel, motorcycle, train), ``handheld`` (rifle, guitar);
* ``builder``: the parts a family adds and their materials; ``textures``: colours
  and generated textures;
* ``pictures``: :func:`preview`, :func:`contact_sheet` and the command line.
"""

from __future__ import annotations

from .library import CATEGORIES, SEEN_CATEGORIES, UNSEEN_CATEGORIES, describe, make_shape, shape_seed
from .pictures import _main, _sample_preview, contact_sheet, preview  # noqa: F401 (private: tests, __main__)
from .textures import texture_checks, texture_fabric, texture_keys, texture_screen, texture_stripes, texture_wood

__all__ = [
    "CATEGORIES",
    "SEEN_CATEGORIES",
    "UNSEEN_CATEGORIES",
    "contact_sheet",
    "describe",
    "make_shape",
    "preview",
    "shape_seed",
    "texture_checks",
    "texture_fabric",
    "texture_keys",
    "texture_screen",
    "texture_stripes",
    "texture_wood",
]
