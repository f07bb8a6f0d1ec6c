"""The shape library: the 19 categories, the family that builds each, and
:func:`make_shape`, a deterministic function of ``(category, index, seed)``."""

from __future__ import annotations

import zlib
from typing import Callable

import numpy as np

from ..mesh.meshdata import Mesh
from .builder import _Builder, _materialise
from .devices import _display, _lamp, _laptop, _loudspeaker, _telephone
from .furniture import _bed, _bench, _bookshelf, _cabinet, _chair, _sofa, _table
from .handheld import _guitar, _rifle
from .vehicles import _airplane, _car, _motorcycle, _train, _vessel

#: The 13 ShapeNet categories the paper trains on.
SEEN_CATEGORIES: tuple[str, ...] = (
    "airplane", "bench", "cabinet", "car", "chair", "display", "lamp",
    "loudspeaker", "rifle", "sofa", "table", "telephone", "vessel",
)  # fmt: skip
#: The paper's 6 unseen ShapeNet categories (never trained on).
UNSEEN_CATEGORIES: tuple[str, ...] = ("bed", "bookshelf", "guitar", "laptop", "motorcycle", "train")
#: All categories, seen first.
CATEGORIES: tuple[str, ...] = SEEN_CATEGORIES + UNSEEN_CATEGORIES


_FAMILIES: dict[str, tuple[Callable[[_Builder], None], str]] = {
    "airplane": (_airplane, "jets, propeller planes and fighters: lofted fuselage, thin swept wings, tail fin and stabiliser, engines"),
    "bench": (_bench, "long benches: slatted or solid seat, frame/panel/leg supports, optional tilted back and arms"),
    "cabinet": (_cabinet, "boxes on plinths or legs with doors, drawers and handles, or open carcasses with shelves"),
    "car": (_car, "sedans, SUVs, sports cars, pickups and vans: rounded body, glass cabin, torus tyres with hubs"),
    "chair": (_chair, "chairs with 3/4 legs, 5-star or pedestal bases, solid/slatted/framed/round backs, optional arms"),
    "display": (_display, "thin screens with bezels on necks, legs or CRT backs, or bare panels"),
    "lamp": (_lamp, "floor, table, desk and arc lamps: base, thin pole or arm, hollow shade, bulb"),
    "loudspeaker": (_loudspeaker, "box, tower, cylindrical and sub speakers with front drivers and surrounds"),
    "rifle": (_rifle, "long thin rifles: barrel, receiver, stock, grip, magazine, optional scope and bipod"),
    "sofa": (_sofa, "sofas with 1-3 seat cushions, back cushions, box/round/no arms, legs, optional chaise"),
    "table": (_table, "rectangular/round/oval tables with 1/3/4 legs or trestles, aprons, optional shelf"),
    "telephone": (_telephone, "smartphones, bar phones with keypads, flip phones and desk phones with handsets"),
    "vessel": (_vessel, "sailboats, motorboats, ships and rowboats: lofted hull, masts and sails or cabins and funnels"),
    "bed": (_bed, "beds: frame on legs, mattress, panel/slatted/round headboard, optional footboard, pillows, blanket"),
    "bookshelf": (_bookshelf, "open bookshelves with 2-7 shelves, optional back and divider, rows of coloured books"),
    "guitar": (_guitar, "acoustic/classical guitars with a sound hole and electric ones: body, neck, head, pegs, strings"),
    "laptop": (_laptop, "laptops: thin base with keyboard and touchpad, screen lid hinged open at an angle"),
    "motorcycle": (_motorcycle, "sport, cruiser, dirt bikes and scooters: two torus wheels with spokes, fork, frame, tank, seat"),
    "train": (_train, "high-speed, diesel and steam trains of 1-3 cars on bogies with wheels and window bands"),
}


def _check_category(category: str) -> None:
    if category not in _FAMILIES:
        raise ValueError(f"unknown procedural category {category!r}; expected one of {', '.join(CATEGORIES)}")


def shape_seed(category: str, index: int, seed: int = 0) -> int:
    """The stable integer seed of a shape: crc32 of the category name mixed with index and seed."""
    return int(np.random.SeedSequence([zlib.crc32(category.encode("utf-8")), int(index), int(seed)]).generate_state(1)[0])


def make_shape(category: str, index: int, seed: int = 0) -> Mesh:
    """Build one procedural shape, deterministically from ``(category, index, seed)``.

    Args:
        category: one of :data:`CATEGORIES`.
        index: instance number (>= 0) within the family.
        seed: dataset-wide seed; a different seed gives a different instance set.
    Returns:
        A :class:`~datagen.mesh.meshdata.Mesh` in the ShapeNet object frame (y up,
        front towards -z), not normalised but roughly unit-sized, with one
        :class:`~datagen.mesh.meshdata.MeshPart` per material; vertices (n, 3)
        float64, faces (m, 3) int64, uv (n, 2) float64 in [0, 1] (OBJ v
        convention), vertex_colors (n, 3) float32 or None, texture (h, w, 3)
        uint8 or None. ``source`` is ``"procedural/<category>/<index>/<seed>"``.
    Raises:
        ValueError: unknown category or negative index.
    """
    _check_category(category)
    if int(index) != index or index < 0:
        raise ValueError(f"make_shape: index must be a non-negative integer, got {index!r}")
    rng = np.random.default_rng(shape_seed(category, index, seed))
    b = _Builder(rng)
    _FAMILIES[category][0](b)
    parts = _materialise(b)
    return Mesh(parts=parts, source=f"procedural/{category}/{int(index)}/{int(seed)}")


def describe(category: str) -> str:
    """One-line description of a category's parametric family."""
    _check_category(category)
    return _FAMILIES[category][1]

