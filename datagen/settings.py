"""The settings of renders and builds, each declared once (:mod:`common.options`).

* :class:`GTConfig` and :class:`RenderConfig`: how one model is rendered (the ``render``
  block of a catalogue entry, the options of ``python -m datagen render``);
* :class:`BuildSettings`: the two keys of a catalogue ``render`` block that are the build's
  (``shard_size``, ``seed``);
* :class:`RenderCommand`, :class:`BuildCommand`, :class:`BuildOptions` and :class:`CapsOptions`:
  the other options of ``render`` and ``build`` (:class:`BuildOptions` is also
  :func:`datagen.build.build`'s ``options``).

Each field's ``help`` is its documentation; its annotation, range and choices are what
the command line (:func:`common.options.add_options`), the catalogue
(:func:`read_render_block`, from :func:`datagen.sources.validate_entry`) and keyword
arguments (:func:`common.options.check_values`) accept. Fields marked :data:`REQUIRED`
must be written in every catalogue entry (after its ``defaults``); a build's resume check
and plan hash take the :data:`RESUME`-marked build options with the render settings
(:meth:`RenderConfig.to_dict`).

A catalogue ``render`` block names a field of :class:`RenderConfig` by its name, the
ground-truth settings in a ``gt`` mapping, or ``U`` and ``gt_method`` at its top level
(:data:`GT_SHORTCUTS`, which win over ``gt``).

This module imports neither numba nor Mitsuba, so that building the command line stays fast.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field

from common import limits
from common.workers import backend_option, jobs_option, scheduler_option
from common.camera import DEFAULT_ELEVATION_RANGE
from common.errors import expected
from .mitsuba.samplers import DEFAULT_SAMPLER, SAMPLERS, check_sampler
from common.options import declared, declared_option, marked, option, problem

#: Mark of the settings every catalogue entry must write (after its ``defaults``).
REQUIRED = "required"
#: Mark of the build options a resumed build must share with the build it resumes.
RESUME = "resume"

GT_METHODS = ("dense", "paper", "raycast")
#: What a fixed-view edge pixel is (docs/DESIGN.md, "What a map means at an edge"): object where the
#: ray through its centre hits (``centre``, the rule of the input views and of builds before this
#: setting), or where any of ``coverage_rays`` x ``coverage_rays`` rays through it hits (``coverage``).
FIXED_EDGE_RULES = ("coverage", "centre")
_OBJECT_UNITS = "object units"


@expected
class SettingError(ValueError):
    """A bad render setting; the message names it as a catalogue writes it (``render.views must be ...``)."""


@dataclass
class GTConfig:
    """How ground-truth maps are made (:func:`datagen.groundtruth.project_maps`)."""

    method: str = option("dense", flag="--gt", choices=GT_METHODS, help=(
        "ground-truth maps: dense (a denser projection sample with the pixel-centre depth and edge rays), "
        "paper (the paper's plain recipe: the stored points, no correction) or raycast "
        "(exact Mitsuba ray casts through the pixel centres; texture still from the projected points)"))
    U: int = option(50, range=(1, 256), unit="sub-pixels per pixel side", marks=(REQUIRED,),
                    help="sub-pixel buffer size of the ground-truth projection (U x U per pixel)")
    density: float = option(4.0, cli=False, range=(0, None), above=True, unit="points per pixel footprint",
                            help="projected points per pixel footprint (at depth 2) of surface area (dense)")
    min_points: int = option(100_000, cli=False, range=(1, None), unit="points",
                             help="fewest points of the projection sample (dense)")
    max_points: int = option(2_000_000, cli=False, range=(1, None), unit="points",
                             help="most points of the projection sample (dense)")
    filter: bool = option(False, cli=False, help="apply the see-through filter (dense)")
    tolerance: float = option(0.01, cli=False, range=(0, None), unit=_OBJECT_UNITS,
                              help="depth margin of the see-through test")
    votes: int = option(7, cli=False, range=(0, 8), unit="neighbours",
                        help="neighbours (of 8) that must agree before the filter replaces or fills a pixel")
    iterations: int = option(2, cli=False, range=(0, None), unit="passes", help="see-through filter passes")
    plane_correction: bool = option(True, cli=False, help=(
        "take the depth where the pixel-centre ray meets the winning point's tangent plane (dense)"))
    max_correction: float = option(0.02, cli=False, range=(0, None), unit=_OBJECT_UNITS,
                                   help="largest depth change the plane correction may make")
    centre_tolerance: float | None = option(0.01, cli=False, range=(0, None), unit=_OBJECT_UNITS, help=(
        "each pixel keeps the visible-surface point (within this depth of the nearest) closest to the "
        "pixel centre (datagen.groundtruth.project_points_centred); none: the nearest point"))
    edge_rays: bool = option(True, cli=False, help=(
        "decide the edge pixels (silhouette, depth steps over edge_tolerance, disagreement with the RGB "
        "alpha) by the ray through their centres (dense; datagen.groundtruth.resolve_edges)"))
    edge_tolerance: float = option(0.02, cli=False, range=(0, None), unit=_OBJECT_UNITS,
                                   help="depth step that makes a pixel an edge pixel")
    fixed_edges: str = option("coverage", cli=False, choices=FIXED_EDGE_RULES, help=(
        "the 8 fixed views' edge pixels (dense, with edge_rays): coverage (object when any of coverage_rays^2 "
        "rays through the pixel hits: a part thinner than a pixel stays connected) or centre (object when the "
        "centre ray hits, as the input views; builds before this setting)"))
    coverage_rays: int = option(4, cli=False, range=(1, 16), unit="rays per pixel side",
                                help="supersampled rays per pixel side of the coverage rule")

    def __post_init__(self):
        if self.method not in GT_METHODS:
            raise ValueError(f"unknown ground-truth method {self.method!r} ({', '.join(GT_METHODS)})")


def _increasing(v) -> str | None:
    return None if v[0] < v[1] else f"must be [lo, hi] with lo < hi, got {v!r}"


@dataclass
class RenderConfig:
    """Render settings of one model (the ``render`` block of a catalogue entry).

    The upper ends of the ranges bound memory: a model's arrays grow with views x resolution**2,
    the ground-truth buffers with resolution**2 x U.
    """

    views: int = option(8, range=(1, 64), unit="views", marks=(REQUIRED,), help="random input views per model")
    resolution: int = option(256, flag="--res", range=(8, 2048), unit="pixels", marks=(REQUIRED,),
                             help="image width = height (focal length 1.875 x the width)")
    spp: int = option(16, range=(1, 4096), unit="samples per pixel", marks=(REQUIRED,),
                      help="Mitsuba samples per pixel of the RGB views")
    sampler: str = option(DEFAULT_SAMPLER, choices=SAMPLERS, help=(
        "Mitsuba sampler of the RGB views (bench/image_quality.py compares them: 16 multijitter samples are "
        "cleaner than 64 independent ones at a third of the time)"))
    points: int = option(100_000, range=(1, 10_000_000), unit="points", marks=(REQUIRED,),
                         help="stored surface points per model (the points dataset)")
    elevation_range: tuple[float, float] = option(DEFAULT_ELEVATION_RANGE, cli=False, range=(-90, 90),
                                                  unit="degrees", check=_increasing, marks=(REQUIRED,),
                                                  help="[lo, hi] elevation of the random input views")
    gt: GTConfig = field(default_factory=GTConfig)
    raycast_check: bool = option(True, cli=False, help=(
        "measure the maps against Mitsuba ray casts (the manifest's figures and the shard's check datasets)"))
    check_stride: int = option(4, range=(1, 256), unit="pixels", help=(
        "the ray-traced check casts through every N-th row and column (1: every pixel, so that the "
        "manifest's figures are exact rather than a 1 / N**2 sample); the raycast method casts through all"))

    def __post_init__(self):
        if int(self.check_stride) != self.check_stride or self.check_stride < 1:
            raise ValueError(f"check_stride must be a positive integer, got {self.check_stride}")
        check_sampler(self.sampler, self.spp)

    @classmethod
    def from_dict(cls, d: Mapping | None) -> "RenderConfig":
        """The settings of a render block (a catalogue entry's, a manifest's ``config.render``);
        :class:`SettingError` (a ValueError) naming a bad key. See :func:`read_render_block`."""
        return read_render_block(d)[0]

    def to_dict(self) -> dict:
        """Plain data (the manifest's ``config.render``; the plan hash of a build)."""
        d = asdict(self)
        d["elevation_range"] = [float(x) for x in self.elevation_range]
        return d


@dataclass(kw_only=True)
class BuildSettings:
    """The build's keys of a catalogue ``render`` block."""

    shard_size: int = option(range=(1, 4096), unit="models", cli=False, marks=(REQUIRED,), help="models per shard")
    seed: int = option(range=(0, None), cli=False, marks=(REQUIRED,), help=(
        "the build seed: every model's seed is a function of it and the model's key (datagen.render.model_seed)"))


#: Ground-truth settings a render block may give at its top level: key -> field of :class:`GTConfig`.
GT_SHORTCUTS = {"U": "U", "gt_method": "method"}

#: The keys of a catalogue render block but ``gt`` (a mapping of :class:`GTConfig` fields): key -> (class, field).
BLOCK_KEYS = {
    **{f.name: (RenderConfig, f.name) for f, _ in declared(RenderConfig)},
    **{key: (GTConfig, name) for key, name in GT_SHORTCUTS.items()},
    **{f.name: (BuildSettings, f.name) for f, _ in declared(BuildSettings)},
}

#: Render settings every catalogue entry must define (after defaults).
RENDER_KEYS = tuple(k for k, (cls, name) in BLOCK_KEYS.items() if name in marked(cls, REQUIRED))


def read_render_block(block: Mapping | None, where: str = "render",
                      required: bool = False) -> tuple[RenderConfig, dict]:
    """The :class:`RenderConfig` of a render block and its :class:`BuildSettings` keys (a dict).

    Every key is checked against its declaration (type, range, choices), then the settings
    together (the sampler's rounding of ``spp``). ``required``: every key of
    :data:`RENDER_KEYS` must be present. Values are kept as written (the plan hash of a
    build is of :meth:`RenderConfig.to_dict`), but ``elevation_range`` (floats).

    Raises:
        SettingError: one line naming the key, ``render.views must be in 1..64, got 0``,
            ``render.gt.votes ...``, ``render: spp 20 with the stratified sampler ...``.
    """
    block = {} if block is None else block
    if not isinstance(block, Mapping):
        raise SettingError(f"{where} must be a mapping")
    if required:
        for key in RENDER_KEYS:
            if key not in block:
                raise SettingError(f"{where}.{key} is missing")
    unknown = [k for k in block if k not in BLOCK_KEYS and k != "gt"]
    if unknown:
        raise SettingError(f"{where}.{unknown[0]} is not a render setting (known: {', '.join(BLOCK_KEYS)}, gt)")
    for key, (cls, name) in BLOCK_KEYS.items():
        if key in block:
            _check(cls, name, block[key], f"{where}.{key}")
    gt = block.get("gt") or {}
    if not isinstance(gt, Mapping):
        raise SettingError(f"{where}.gt must be a mapping of ground-truth settings, got {gt!r}")
    for key, value in gt.items():
        try:
            declared_option(GTConfig, str(key))
        except KeyError:
            known = ", ".join(f.name for f, _ in declared(GTConfig))
            raise SettingError(f"{where}.gt.{key} is not a ground-truth setting (known: {known})") from None
        _check(GTConfig, str(key), value, f"{where}.gt.{key}")
    gt = {**gt, **{name: block[key] for key, name in GT_SHORTCUTS.items() if key in block}}
    kw = {k: block[k] for k, (cls, _) in BLOCK_KEYS.items() if cls is RenderConfig and k in block}
    if "elevation_range" in kw:
        kw["elevation_range"] = tuple(float(x) for x in kw["elevation_range"])
    try:
        cfg = RenderConfig(gt=GTConfig(**gt), **kw)
    except ValueError as e:
        raise SettingError(f"{where}: {e}") from None
    return cfg, {k: block[k] for k, (cls, _) in BLOCK_KEYS.items() if cls is BuildSettings and k in block}


def _check(cls, name: str, value, key: str) -> None:
    text = problem(cls, name, value)
    if text:
        raise SettingError(f"{key} {text}")


STRICT_MATERIALS_HELP = (
    "refuse a model whose MTL file or texture image is missing, instead of rendering it with the default "
    "material (its Kd, else grey 0.7) and recording it as degraded")


@dataclass(kw_only=True)
class RenderCommand:
    """``python -m datagen render``'s options besides the render settings."""

    mesh: str = option(positional=True, help=(
        "a mesh file (OBJ/PLY/OFF/GLB/GLTF/STL) or procedural/<category>/<index>[/<seed>]"))
    out: str = option(help="the folder of the one-model dataset to write")
    seed: int = option(0, range=(0, 2**63 - 1), help="the model's seed (its views, surface samples and render noise)")
    root: str | None = option(None, default_text=(
        "the ShapeNetCore model folder for <synset>/<id>/model.obj and <synset>/<id>/models/model_normalized.obj, "
        "else the mesh file's folder"),
        help="folder the model may read its MTL and textures from, and its key is relative to")
    strict_materials: bool = option(False, help=STRICT_MATERIALS_HELP)
    force: bool = option(False, help="replace an output folder that render wrote (refused for any other folder)")


def limit_option(help: str = "at most N models per category"):
    return option(None, range=(1, None), unit="models per category", default_text="no limit", help=help)


@dataclass(kw_only=True)
class BuildCommand:
    """``python -m datagen build``'s arguments besides the :class:`BuildOptions`: the dataset and its folder."""

    name: str = option(positional=True, help="a dataset of the catalogue")
    out: str = option(help="the dataset folder (a rerun into it resumes the build)")


@dataclass(kw_only=True)
class BuildOptions:
    """The options of a build: :func:`datagen.build.build`'s ``options``, and ``python -m datagen
    build``'s besides the :class:`BuildCommand` ones."""

    source_root: str | None = option(None, default_text="the entry's source.root",
                                     help="ShapeNetCore / Pix3D / mesh folder root")
    jobs: int = jobs_option()
    backend: str = backend_option()
    scheduler: str | None = scheduler_option()
    limit: int | None = limit_option()
    catalogue: str | None = option(None, default_text="data_manifest.yaml",
                                   help="another catalogue file instead of data_manifest.yaml")
    entry: dict | None = option(None, cli=False, default_text="the catalogue's entry of the name",
                                help="the catalogue entry to build")
    quiet: bool = option(False, help="no progress bar")
    strict_materials: bool = option(False, marks=(RESUME,), help=(
        STRICT_MATERIALS_HELP + " (or the catalogue entry's strict_materials: true)"))
    recycle: int = option(8, cli=False, range=(1, None), unit="shards", help=(
        "worker processes are replaced after rendering this many shards each"))


def _cap_option(cap: limits.Cap, help: str):
    return option(None, range=(1, None), unit=cap.unit, default_text=f"{cap.default:,}, or {cap.env}", help=help)


@dataclass(kw_only=True)
class CapsOptions:
    """The resource caps a command may raise (:mod:`common.limits`)."""

    max_faces: int | None = _cap_option(limits.FACES, "raise the triangle cap of one model")
    max_texture_pixels: int | None = _cap_option(limits.IMAGE_PIXELS, "raise the texture pixel cap")
    max_mesh_bytes: int | None = _cap_option(limits.MESH_BYTES, "raise the mesh file size cap")
