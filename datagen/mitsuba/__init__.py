"""Mitsuba 3 rendering: variant selection, RGB input views and ray-cast reference maps.

Conventions are the project's (docs/DESIGN.md): OpenCV camera axes,
world-to-camera extrinsics ``x_cam = R @ x_obj + t``, intrinsics from
:func:`common.camera.intrinsics`, pixel centres at ``(u + 0.5, v + 0.5)`` and
depth as camera-space z (the rays: :func:`common.camera.pixel_rays_at`). The mesh
stays at the identity in the scene, so the world frame is the object frame.

Mitsuba is imported lazily inside functions so that ``import datagen`` stays
light. The variant is chosen once per process by :func:`select_variant`:
``llvm_ad_rgb`` when a child-process probe proves that it renders (some libLLVM
builds abort the whole process on the first render, so it is never tried
in-process), else ``scalar_rgb``.

Colour handling: textures are uint8 sRGB images and are linearised by Mitsuba
(``raw=False``); vertex colours and material colours are display (sRGB) values
in [0, 1] and are linearised here, so a surface lit with unit radiance shows the
stored colour. Renders are composited over a black background and converted to
sRGB uint8.

Modules:

* ``variant``: :func:`select_variant`, :func:`variant_info`, :func:`probe_variant`,
  :func:`libllvm_candidates` (LLVM probed in a child process, the decision cached);
* ``samplers``: :data:`SAMPLERS`, :data:`DEFAULT_SAMPLER`, :func:`sampler_spp`,
  :func:`check_sampler` (no Mitsuba import);
* ``meshes``: :func:`make_mitsuba_mesh` and the sRGB conversions;
* ``scene``: :class:`MitsubaScene` (``render_rgb``, ``ray_cast``, ``cast_pixels``),
  :func:`render_rgb_bare`, :func:`sensor_to_world`, the lights.
"""

from __future__ import annotations

from .meshes import linear_to_srgb_u8, make_mitsuba_mesh, srgb_to_linear
from .samplers import DEFAULT_SAMPLER, SAMPLERS, check_sampler, sampler_spp
from .scene import (AMBIENT_RADIANCE, HEADLIGHT_DIRECTION_CAM, HEADLIGHT_IRRADIANCE, MAX_DEPTH, MitsubaScene,
                    render_rgb_bare, sensor_to_world)
from .variant import (CACHE_ENV, MIN_LLVM_MAJOR, PROBE_TIMEOUT_S, SUPPORTED_VARIANTS, VARIANT_ENV,
                      libllvm_candidates, probe_variant, select_variant, variant_info)

__all__ = [
    "AMBIENT_RADIANCE", "CACHE_ENV", "DEFAULT_SAMPLER", "HEADLIGHT_DIRECTION_CAM", "HEADLIGHT_IRRADIANCE",
    "MAX_DEPTH", "MIN_LLVM_MAJOR", "PROBE_TIMEOUT_S", "SAMPLERS", "SUPPORTED_VARIANTS", "VARIANT_ENV",
    "MitsubaScene", "check_sampler", "libllvm_candidates", "linear_to_srgb_u8", "make_mitsuba_mesh",
    "probe_variant", "render_rgb_bare", "sampler_spp", "select_variant", "sensor_to_world", "srgb_to_linear",
    "variant_info",
]
