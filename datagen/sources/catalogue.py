"""The dataset catalogue.

``data_manifest.yaml`` at the top of the repository lists the datasets that
can be built. :func:`load_catalogue` reads it with ``yaml.safe_load`` (Python
object tags are refused) and validates it; :func:`catalogue_entry` returns
one dataset's entry with the catalogue's defaults filled in;
:func:`resolve_source` turns an entry into its list of model references.
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from common.errors import expected
from common.options import problem
from ..settings import RENDER_KEYS, BuildOptions, SettingError, read_render_block
from .folder import MESH_EXTENSIONS, list_folder
from .pix3d import PIX3D_SEEN, PIX3D_UNSEEN, list_pix3d
from .procedural import _check_procedural_names, list_procedural
from .refs import SPLITS, ModelRef, SourceError
from .shapenet import PAPER_CATEGORIES, list_shapenet, shapenet_synset
from .splits import DEFAULT_TEST_FRACTION, DEFAULT_VAL_FRACTION, _check_fractions

logger = logging.getLogger(__package__)

#: Known source types of catalogue entries.
SOURCE_TYPES = ("procedural", "shapenet", "folder", "pix3d")
__all__ = ["RENDER_KEYS", "SOURCE_TYPES", "CatalogueError", "apply_limit", "catalogue_entry", "load_catalogue",
           "resolve_source", "summarise", "validate_entry"]

_DEFAULT_CATALOGUE = Path(__file__).resolve().parent.parent.parent / "data_manifest.yaml"


@expected
class CatalogueError(ValueError):
    """The dataset catalogue (data_manifest.yaml) is unreadable or invalid."""


def _cat_error(path, msg) -> CatalogueError:
    return CatalogueError(f"catalogue {path}: {msg}")


def _merge(defaults: Mapping, entry: Mapping) -> dict:
    out = {k: v for k, v in entry.items()}
    for section, dvals in defaults.items():
        if isinstance(dvals, Mapping):
            out[section] = {**dvals, **(entry.get(section) or {})}
        elif section not in out:
            out[section] = dvals
    return out


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def validate_entry(name: str, entry: Mapping, where: str = "catalogue") -> None:
    """Check one (defaults-merged) catalogue entry; CatalogueError naming the field otherwise."""
    msg = _fields_problem(entry) or _categories_problem(entry["categories"])
    if msg is None:
        cats = entry["categories"]
        seen, unseen = list(cats.get("seen") or []), list(cats.get("unseen") or [])
        msg = (_source_problem(entry["source"], seen, unseen) or _build_problem(entry)
               or _splits_problem(entry["splits"]) or _render_problem(entry["render"]))
    if msg is not None:
        raise CatalogueError(f"{where}: dataset {name!r}: {msg}")


def _fields_problem(entry) -> str | None:
    """Why an entry is no mapping with the required fields, a description and a source type."""
    if not isinstance(entry, Mapping):
        return "entry must be a mapping"
    for k in ("description", "source", "categories", "splits", "render"):
        if k not in entry:
            return f"missing field {k!r}"
    if not isinstance(entry["description"], str) or not entry["description"].strip():
        return "description must be a non-empty string"
    src = entry["source"]
    if not isinstance(src, Mapping):
        return "source must be a mapping with a 'type'"
    if src.get("type") not in SOURCE_TYPES:
        return f"source.type must be one of {SOURCE_TYPES}, got {src.get('type')!r}"
    return None


def _categories_problem(cats) -> str | None:
    """Why ``categories`` is not lists of seen and unseen category names, apart."""
    if not isinstance(cats, Mapping) or set(cats) - {"seen", "unseen"}:
        return "categories must be a mapping with keys 'seen' and/or 'unseen'"
    seen, unseen = list(cats.get("seen") or []), list(cats.get("unseen") or [])
    if not seen and not unseen:
        return "categories: give at least one seen or unseen category"
    if not all(isinstance(c, str) for c in seen + unseen):
        return "categories must be lists of strings"
    if set(seen) & set(unseen):
        return f"categories both seen and unseen: {sorted(set(seen) & set(unseen))}"
    return None


def _source_problem(src: Mapping, seen: list, unseen: list) -> str | None:
    """Why ``source`` does not fit its type or the categories, or names a path that is no string."""
    stype = src["type"]
    msg = None
    if stype == "procedural":
        msg = _procedural_problem(src, seen, unseen)
    elif stype == "shapenet":
        for c in seen + unseen:
            try:
                shapenet_synset(c)
            except ValueError as exc:
                return str(exc)
        if src.get("version", "auto") not in ("auto", "v1", "v2"):
            msg = "source.version must be auto, v1 or v2"
    elif stype == "pix3d":
        known = set(PIX3D_SEEN) | set(PIX3D_UNSEEN)
        unknown = [c for c in seen + unseen if c not in known]
        if unknown:
            msg = f"unknown Pix3D categories {unknown}; known: {sorted(known)}"
    elif stype == "folder":
        exts = src.get("extensions", list(MESH_EXTENSIONS))
        if not isinstance(exts, list) or not all(isinstance(e, str) for e in exts) or not exts:
            msg = "source.extensions must be a list of file extensions"
    if msg is not None:
        return msg
    for k in ("root", "denylist", "split_file"):
        if src.get(k) is not None and not isinstance(src[k], str):
            return f"source.{k} must be a path string or null"
    return None


def _procedural_problem(src: Mapping, seen: list, unseen: list) -> str | None:
    """Why a procedural source's categories, seed or counts are bad."""
    unknown = [c for c in seen + unseen if c not in PAPER_CATEGORIES]
    if unknown:
        return f"unknown procedural categories {unknown}; known: {list(PAPER_CATEGORIES)}"
    if not _is_int(src.get("seed")):
        return "source.seed must be an int"
    pc = src.get("per_category")
    if _is_int(pc):
        if pc < 0:
            return "source.per_category must be >= 0"
    elif isinstance(pc, Mapping):
        if set(seen) - set(pc):
            return f"source.per_category lacks counts for {sorted(set(seen) - set(pc))}"
        if not all(_is_int(v) and v >= 0 for v in pc.values()):
            return "source.per_category values must be ints >= 0"
    else:
        return "source.per_category must be an int or a mapping category -> int"
    if "split_models" in src and not (_is_int(src["split_models"]) and src["split_models"] >= 1):
        return "source.split_models must be an int >= 1"
    pu = src.get("per_category_unseen", pc if _is_int(pc) else None)
    lacking = [c for c in unseen if not (isinstance(pc, Mapping) and c in pc)]
    if lacking and not (_is_int(pu) and pu >= 0):
        return f"source.per_category_unseen must be an int >= 0 (no count for {lacking})"
    return None


def _build_problem(entry: Mapping) -> str | None:
    """Why the entry's ``strict_materials`` or ``limit`` is bad."""
    strict = problem(BuildOptions, "strict_materials", entry.get("strict_materials", False))
    if strict:
        return f"strict_materials {strict}"
    limit = entry.get("limit")
    if limit is not None and not (_is_int(limit) and limit > 0) and not (
        isinstance(limit, Mapping) and all(_is_int(v) and v > 0 for v in limit.values())
    ):
        return "limit must be a positive int or a mapping category -> positive int"
    return None


def _splits_problem(sp) -> str | None:
    """Why the ``splits`` block is bad."""
    if not isinstance(sp, Mapping) or sp.get("rule") not in ("sha256", "fixed-test"):
        return "splits.rule must be 'sha256' (hash split) or 'fixed-test' (every model test)"
    tf, vf = sp.get("test_fraction", DEFAULT_TEST_FRACTION), sp.get("val_fraction", DEFAULT_VAL_FRACTION)
    try:
        _check_fractions(float(tf), float(vf))
    except (TypeError, ValueError) as exc:
        return f"splits: {exc}"
    if sp.get("unseen", "test") not in ("test", "sha256"):
        return "splits.unseen must be 'test' (all unseen models are test) or 'sha256'"
    return None


def _render_problem(render) -> str | None:
    """Why the ``render`` block is bad (:func:`datagen.settings.read_render_block`)."""
    try:
        read_render_block(render, required=True)
    except SettingError as e:
        return str(e)
    return None


def load_catalogue(path: str | os.PathLike | None = None) -> dict:
    """Read and validate the dataset catalogue (default: the repository's ``data_manifest.yaml``).

    Returns the plain mapping as written (``defaults`` not yet merged; see
    :func:`catalogue_entry`). Raises :class:`CatalogueError` (a ValueError)
    naming the file for unreadable YAML, Python object tags and invalid entries.
    """
    path = Path(path) if path is not None else _DEFAULT_CATALOGUE
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise _cat_error(path, f"cannot read ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.constructor.ConstructorError as exc:
        raise _cat_error(
            path, f"only plain YAML is allowed (no Python object or other custom tags): {exc.problem}"
        ) from None
    except yaml.YAMLError as exc:
        raise _cat_error(path, f"invalid YAML: {exc}") from None
    if not isinstance(data, Mapping) or not isinstance(data.get("datasets"), Mapping) or not data["datasets"]:
        raise _cat_error(path, "expected a mapping with a non-empty 'datasets' mapping")
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, Mapping):
        raise _cat_error(path, "'defaults' must be a mapping")
    for name, entry in data["datasets"].items():
        if not isinstance(entry, Mapping):
            raise _cat_error(path, f"dataset {name!r}: entry must be a mapping")
        validate_entry(str(name), _merge(defaults, entry), where=f"catalogue {path}")
    return dict(data)


def catalogue_entry(name: str, path: str | os.PathLike | None = None) -> dict:
    """One dataset of the catalogue, defaults merged, plus ``name`` and ``catalogue`` (the file's path)."""
    path = Path(path) if path is not None else _DEFAULT_CATALOGUE
    data = load_catalogue(path)
    if name not in data["datasets"]:
        raise CatalogueError(f"catalogue {path}: no dataset {name!r}; known: {sorted(data['datasets'])}")
    entry = _merge(data.get("defaults") or {}, data["datasets"][name])
    entry["name"] = name
    entry["catalogue"] = str(path.resolve())
    return entry


def _subset_rank(key: str) -> str:
    return hashlib.sha256(f"subset/{key}".encode("utf-8")).hexdigest()


def apply_limit(refs: list[ModelRef], limit: int | Mapping[str, int] | None) -> list[ModelRef]:
    """At most ``limit`` refs per category (int for all, or ``{category: n}``), in input order.

    The kept refs are those with the smallest ``sha256("subset/" + key)``: a
    stable pseudo-random subset, independent of the split hash and of the
    input order. Categories missing from a mapping are not limited.
    """
    if limit is None:
        return list(refs)
    by_cat: dict[str, list[ModelRef]] = {}
    for r in refs:
        by_cat.setdefault(r.category, []).append(r)
    kept: set[str] = set()
    for cat, rs in by_cat.items():
        n = limit.get(cat) if isinstance(limit, Mapping) else limit
        rs = sorted(rs, key=lambda r: _subset_rank(r.key))
        kept.update(r.key for r in (rs if n is None else rs[:n]))
    return [r for r in refs if r.key in kept]


def _entry_path(entry: Mapping, p: str | None) -> str | None:
    if p is None:
        return None
    p = os.path.expanduser(p)
    if not os.path.isabs(p) and entry.get("catalogue"):
        p = os.path.join(os.path.dirname(entry["catalogue"]), p)
    return p


def resolve_source(
    entry: Mapping[str, Any],
    source_root: str | os.PathLike | None = None,
    *,
    skipped: list | None = None,
) -> list[ModelRef]:
    """The model references of a catalogue entry (as from :func:`catalogue_entry`).

    Dispatches on ``entry["source"]["type"]``; keeps the entry's seen + unseen
    categories; unseen categories are all ``test`` when ``splits.unseen`` is
    ``"test"`` (default); ``splits.rule: fixed-test`` makes every model test;
    applies ``source.denylist`` (path, relative to the catalogue's folder),
    ``source.split_file`` and ``limit`` (per category, :func:`apply_limit`).

    Args:
        entry: a validated catalogue entry.
        source_root: folder of the source data (ShapeNet, Pix3D, folder);
            overrides ``source.root``.
        skipped: if given, ``(path, reason)`` of skipped models is appended.
    """
    name = entry.get("name", "<entry>")
    validate_entry(name, entry)
    src = entry["source"]
    stype = src["type"]
    seen = list(entry["categories"].get("seen") or [])
    unseen = list(entry["categories"].get("unseen") or [])
    sp = entry["splits"]
    tf = float(sp.get("test_fraction", DEFAULT_TEST_FRACTION))
    vf = float(sp.get("val_fraction", DEFAULT_VAL_FRACTION))
    test_only = unseen if sp.get("unseen", "test") == "test" else []
    if sp["rule"] == "fixed-test":
        test_only = seen + unseen
    denylist = _entry_path(entry, src.get("denylist"))
    split_file = _entry_path(entry, src.get("split_file"))
    root = str(source_root) if source_root is not None else _entry_path(entry, src.get("root"))
    if stype != "procedural" and root is None:
        raise SourceError(f"dataset {name!r}: a {stype} source needs its root folder (--source-root)")
    if root is not None and not Path(root).is_dir():
        what = "--source-root" if source_root is not None else f"dataset {name!r}: source root"
        raise SourceError(f"{what} {root}: {'not a folder' if Path(root).exists() else 'no such folder'}")

    if stype == "procedural":
        pc = src["per_category"]
        counts = dict(pc) if isinstance(pc, Mapping) else {c: pc for c in seen}
        pu = src.get("per_category_unseen", pc if _is_int(pc) else None)
        for c in unseen:
            counts.setdefault(c, pu)
        _check_procedural_names(seen + unseen, name)
        refs = list_procedural(seen + unseen, counts, src["seed"], test_fraction=tf, val_fraction=vf,
                               test_only=test_only, denylist=denylist, split_models=src.get("split_models"))
    elif stype == "shapenet":
        refs = list_shapenet(root, seen + unseen, denylist, src.get("version", "auto"), test_fraction=tf,
                             val_fraction=vf, split_overrides=split_file, test_only=test_only, skipped=skipped)
    elif stype == "folder":
        refs = list_folder(root, src.get("extensions", MESH_EXTENSIONS), src.get("category"),
                           categories=seen + unseen, denylist=denylist, test_fraction=tf, val_fraction=vf,
                           split_overrides=split_file, test_only=test_only)
    else:
        refs = list_pix3d(root, seen + unseen, drop_slightly_occluded=bool(src.get("drop_slightly_occluded", True)),
                          denylist=denylist, skipped=skipped)
    refs = apply_limit(refs, entry.get("limit"))
    if not refs:
        logger.warning("dataset %r: the source lists no models", name)
    return refs


def summarise(refs: Iterable[ModelRef]) -> dict[str, dict[str, int]]:
    """``{category: {split: count}}`` of a list of refs (for logs and manifests)."""
    out: dict[str, dict[str, int]] = {}
    for r in refs:
        d = out.setdefault(r.category, {s: 0 for s in SPLITS})
        d[r.split] += 1
    return dict(sorted(out.items()))
