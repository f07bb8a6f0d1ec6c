"""The Mitsuba samplers the RGB views may use, and Mitsuba's rounding of their sample counts
(no Mitsuba import: the catalogue and the command line check settings with it)."""

from __future__ import annotations

import math

#: Mitsuba samplers the RGB views may use (``bench/image_quality.py`` compares them).
SAMPLERS = ("independent", "stratified", "multijitter", "ldsampler")
#: The default sampler (with :data:`datagen.render.RenderConfig`'s spp; see DESIGN.md, "Input views").
DEFAULT_SAMPLER = "multijitter"


def sampler_spp(sampler: str, spp: int) -> int:
    """Samples per pixel Mitsuba 3 renders when ``sampler`` is asked for ``spp`` (its rounding).

    stratified: the next square; multijitter: ``b * ceil(spp / b)`` with ``b = floor(sqrt(spp))``;
    ldsampler: the next power of 4 (at least 4); independent: ``spp``. A test checks these
    against Mitsuba's own samplers.
    """
    spp = int(spp)
    if sampler == "stratified":
        return math.ceil(math.sqrt(spp)) ** 2
    if sampler == "multijitter":
        b = max(math.isqrt(spp), 1)
        return b * math.ceil(spp / b)
    if sampler == "ldsampler":
        p = 4
        while p < spp:
            p *= 4
        return p
    return spp


def check_sampler(sampler: str, spp: int | None = None) -> None:
    """ValueError unless ``sampler`` is one of :data:`SAMPLERS` and renders ``spp`` without rounding."""
    if sampler not in SAMPLERS:
        raise ValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
    if spp is not None and sampler_spp(sampler, spp) != int(spp):
        raise ValueError(f"spp {spp} with the {sampler} sampler would render {sampler_spp(sampler, spp)} "
                         "samples per pixel; ask for that number")
