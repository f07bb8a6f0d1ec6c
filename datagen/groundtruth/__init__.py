"""Ground-truth maps by point projection, and their agreement with a ray cast.

The paper renders ground-truth depth and texture views by projecting 100,000
sampled points with a 50 x 50 sub-pixel buffer. Points are infinitely small, so
where fewer than about one point falls in a pixel the back of the object shows
through the front (docs/DESIGN.md, "see-through"). The default method here
stays a point projection but fixes that in two ways, both measured against
Mitsuba ray casts (``agreement``):

1. Density: the maps are projected from a denser sample than the stored
   ``points`` (``density`` points per pixel footprint at the camera distance,
   from the mesh's surface area), seeded from the model's seed.
2. A see-through filter: a pixel whose depth lies behind at least ``votes`` of
   its 8 neighbours by more than ``tolerance`` (a speck of back surface seen
   through a gap between front points), or an empty pixel with at least
   ``votes`` filled neighbours (a hole), takes the point of its neighbour of
   median depth. Pixels at real depth edges have far fewer such neighbours and
   are left alone.

3. Depth at the pixel centre: the winning point is a sample somewhere in the
   pixel's footprint, so at grazing angles its depth can differ from the
   surface's depth at the pixel centre (what a ray cast measures) by more
   than the tolerance. With ``plane_correction`` the point carries its
   surface normal and the depth is taken where the pixel-centre ray meets the
   point's tangent plane (a surfel), the change bounded by ``max_correction``.

``method="paper"`` is the plain recipe (the stored points, U = 50, no filter).

Modules, in the order the maps are made:

* ``config``: :class:`GTConfig`, :func:`surface_area`, :func:`projection_sample_size`;
* ``projection``: :func:`project_points` (the U x U sub-pixel buffer with a true z-test),
  :func:`project_points_centred`, :func:`gather` (compiled with numba when importable);
* ``filters``: :func:`see_through_filter`; ``planes``: :func:`plane_depth`;
* ``edges``: :func:`edge_pixels`, :func:`resolve_edges` (the pixel-centre ray decides);
* ``maps``: :func:`project_maps` (all of the above for V views), :func:`coords_from_depth`,
  :func:`agreement`;
* ``fidelity``: the independent referee, an Embree ray cast through a shard row's cameras
  (:func:`~.fidelity.check_row`, :data:`~.fidelity.TARGETS`, :func:`~.fidelity.corpus_meshes`;
  imported from there, not re-exported here).

The compiled kernels are module-level functions (``cache=True``) so that numba's disk
cache is found again by the next process.
"""

from __future__ import annotations

from .config import GTConfig, projection_sample_size, surface_area
from .edges import edge_pixels, resolve_edges
from .filters import see_through_filter
from .maps import agreement, coords_from_depth, project_maps
from .planes import plane_depth
from common.projection import NEAR, gather, project_points, project_points_centred

__all__ = [
    "NEAR", "GTConfig", "agreement", "coords_from_depth", "edge_pixels", "gather", "plane_depth", "project_maps",
    "project_points", "project_points_centred", "projection_sample_size", "resolve_edges", "see_through_filter",
    "surface_area",
]
