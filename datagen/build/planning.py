"""The plan of a build, a pure function of the catalogue entry and the source listing: the
models sorted by key, cut into shards of ``shard_size``, each shard with the hash of what
makes it (:func:`_plan_hash`: a resumed build keeps a finished shard only under the same hash)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from common.options import declared_option, marked
from .. import shards
from ..settings import RESUME, BuildOptions, RenderConfig, read_render_block
from ..sources.pix3d_photos import source_settings
from .errors import BuildError


@dataclass
class BuildPlan:
    """What a build of catalogue entry ``entry`` (named ``name``) renders, decided before any work."""

    name: str
    entry: dict
    render: dict  # the render settings (RenderConfig.to_dict)
    seed: int  # the build seed (every model's seed comes from it and the model's key)
    shard_size: int
    refs: list  # the ModelRefs, sorted by key
    source_root: str | None = None
    strict_materials: bool = False  # the option's, else the entry's
    skipped: list = field(default_factory=list)  # (record, reason) of the source records the listing refused
    photo: dict | None = None  # Pix3D photo settings (datagen.sources.pix3d_photos.source_settings), None otherwise

    def chunks(self) -> list[list]:
        """The models of each shard."""
        return [self.refs[i:i + self.shard_size] for i in range(0, len(self.refs), self.shard_size)]

    def hashes(self) -> list[str]:
        """The plan hash of each shard."""
        return [_plan_hash(self.render, self.seed, [r.key for r in c], self.strict_materials, self.photo)
                for c in self.chunks()]


def make_plan(name: str, entry: dict, options: BuildOptions) -> BuildPlan:
    """The :class:`BuildPlan` of catalogue entry ``entry`` with the build ``options``; BuildError
    when the entry's photo settings are bad or its source lists no models."""
    skipped: list = []
    render, seed, shard_size, refs = plan(entry, options.source_root, options.limit, name, skipped)
    try:
        photo = source_settings(entry.get("source") or {})
    except ValueError as e:
        raise BuildError(f"dataset {name!r}: {e}") from None
    if not refs:
        raise BuildError(f"dataset {name!r}: the source lists no models"
                         + (f" ({len(skipped)} records skipped; first: {skipped[0][0]}: {skipped[0][1]})"
                            if skipped else ""))
    strict = options.strict_materials or bool(entry.get("strict_materials", False))
    return BuildPlan(name, entry, render, seed, shard_size, refs, options.source_root, strict, skipped, photo)


def plan(entry: dict, source_root=None, limit: int | None = None, name: str = "", skipped: list | None = None):
    """(render config dict, build seed, shard size, refs sorted by key) of a catalogue entry.

    ``skipped``: receives ``(record, reason)`` of the source records the listing refused."""
    from ..sources import resolve_source, validate_entry

    validate_entry(name or entry.get("name", "<entry>"), entry)  # (the render block with every other field)
    cfg, keys = read_render_block(entry["render"])
    shard_size, build_seed = int(keys["shard_size"]), int(keys["seed"])
    if limit is not None:
        entry = {**entry, "limit": int(limit)}
    refs = resolve_source(entry, source_root, skipped=skipped)
    refs = sorted(refs, key=lambda r: r.key)
    return cfg.to_dict(), build_seed, shard_size, refs


def parse_model_spec(spec: str, root=None):
    """A ModelRef from a command-line spec: a mesh path (root, key and category by
    :func:`datagen.sources.model_ref_for_file`, so ShapeNetCore layouts are recognised;
    ``root`` for other layouts), or ``procedural/<category>/<index>[/<seed>]``."""
    from ..sources import ModelRef, make_extra, model_ref_for_file

    p = Path(spec)
    if spec.startswith("procedural/") and not p.exists():
        parts = spec.split("/")
        if len(parts) not in (3, 4):
            raise ValueError(f"procedural spec must be procedural/<category>/<index>[/<seed>], got {spec!r}")
        cat, idx = parts[1], int(parts[2])
        seed = int(parts[3]) if len(parts) == 4 else 0
        return ModelRef(key=f"procedural/{cat}/{idx}", category=cat, split="test", path=None, root=None,
                        synset=None, extra=make_extra(category=cat, index=idx, seed=seed))
    return model_ref_for_file(p, root)


def _resumed(**values) -> dict:
    """The build options a resumed build must share (:data:`datagen.settings.RESUME`): name -> value."""
    assert set(values) == set(marked(BuildOptions, RESUME)), values
    return values


#: The schema number inside every plan hash: 1, the shard schema when the hash was defined. It
#: stays 1 under later schemas (:data:`datagen.shards.SCHEMA_VERSION`), so that a plan keeps its
#: hash; a shard of another schema is kept out of a resume by the manifest's version check.
PLAN_HASH_SCHEMA = 1


def _plan_hash(render: dict, build_seed: int, keys: list[str], strict_materials: bool = False,
               photo: dict | None = None) -> str:
    gt = render.get("gt")
    if isinstance(gt, dict) and gt.get("fixed_edges") == "centre":
        # the rule of every build before the setting existed: those shards keep their hash
        render = {**render, "gt": {k: v for k, v in gt.items() if k not in ("fixed_edges", "coverage_rays")}}
    plan = {"render": render, "seed": build_seed, "keys": keys, "schema": PLAN_HASH_SCHEMA}
    for name, value in _resumed(strict_materials=strict_materials).items():
        if value != declared_option(BuildOptions, name)[0].default:
            plan[name] = value  # (only when not the default, so that the shards of earlier builds keep their hash)
    # the effective sampler: a render block without one meant another sampler in earlier versions
    plan["sampler"] = render.get("sampler", RenderConfig.sampler)
    if photo is not None:
        plan["photo"] = photo
    blob = json.dumps(plan, sort_keys=True)
    return hashlib.sha256(blob.encode("utf-8", "surrogateescape")).hexdigest()[:16]
