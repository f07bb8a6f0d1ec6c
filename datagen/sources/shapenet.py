"""ShapeNetCore v1 (``<root>/<synset>/<id>/model.obj``) and v2
(``<root>/<synset>/<id>/models/model_normalized.obj``, textures in ``<root>/<synset>/<id>/images/``,
referenced as ``../images/...`` from the MTL), detected per model, with or without
``taxonomy.json``: :func:`list_shapenet`; the category tables (the paper's 13 seen and 6 unseen
categories, the other synsets' names, aliases)."""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

from .denylist import resolve_denylist
from .refs import ModelRef, SourceError, _skip, make_extra
from .splits import DEFAULT_TEST_FRACTION, DEFAULT_VAL_FRACTION, _check_fractions, _overrides, listed_split

logger = logging.getLogger(__package__)

#: The paper's 13 training ("seen") categories: name -> ShapeNetCore synset id.
SHAPENET_SEEN: dict[str, str] = {
    "airplane": "02691156",
    "bench": "02828884",
    "cabinet": "02933112",
    "car": "02958343",
    "chair": "03001627",
    "display": "03211117",
    "lamp": "03636649",
    "loudspeaker": "03691459",
    "rifle": "04090263",
    "sofa": "04256520",
    "table": "04379243",
    "telephone": "04401088",
    "vessel": "04530566",
}
#: The paper's 6 unseen ShapeNet categories: name -> synset id.
SHAPENET_UNSEEN: dict[str, str] = {
    "bed": "02818832",
    "bookshelf": "02871439",
    "guitar": "03467517",
    "laptop": "03642806",
    "motorcycle": "03790512",
    "train": "04468005",
}
#: Names of the other ShapeNetCore synsets, used only to name them when
#: ``taxonomy.json`` is absent (first word of ShapeNet's own name).
SHAPENET_OTHER: dict[str, str] = {
    "ashcan": "02747177",
    "bag": "02773838",
    "basket": "02801938",
    "bathtub": "02808440",
    "bicycle": "02834778",
    "birdhouse": "02843684",
    "bottle": "02876657",
    "bowl": "02880940",
    "bus": "02924116",
    "camera": "02942699",
    "can": "02946921",
    "cap": "02954340",
    "cellphone": "02992529",
    "clock": "03046257",
    "keyboard": "03085013",
    "dishwasher": "03207941",
    "earphone": "03261776",
    "faucet": "03325088",
    "file": "03337140",
    "helmet": "03513137",
    "jar": "03593526",
    "knife": "03624134",
    "mailbox": "03710193",
    "microphone": "03759954",
    "microwave": "03761084",
    "mug": "03797390",
    "piano": "03928116",
    "pillow": "03938244",
    "pistol": "03948459",
    "pot": "03991062",
    "printer": "04004475",
    "remote": "04074963",
    "rocket": "04099429",
    "skateboard": "04225987",
    "stove": "04330267",
    "tower": "04460130",
    "washer": "04554684",
}
#: Other accepted spellings of category names (for filters): alias -> name.
CATEGORY_ALIASES: dict[str, str] = {
    "aeroplane": "airplane",
    "plane": "airplane",
    "monitor": "display",
    "speaker": "loudspeaker",
    "phone": "telephone",
    "watercraft": "vessel",
    "boat": "vessel",
    "couch": "sofa",
    "motorbike": "motorcycle",
}
#: Every built-in synset id -> name.
SYNSET_NAMES: dict[str, str] = {
    s: n for table in (SHAPENET_SEEN, SHAPENET_UNSEEN, SHAPENET_OTHER) for n, s in table.items()
}
#: The paper's seen + unseen ShapeNet categories (the procedural library's names too).
PAPER_CATEGORIES: tuple[str, ...] = tuple(SHAPENET_SEEN) + tuple(SHAPENET_UNSEEN)

_SYNSET_RE = re.compile(r"^\d{8}$")


def read_taxonomy(path: str | os.PathLike) -> dict[str, str]:
    """``{synset id: full name}`` from ShapeNet's ``taxonomy.json`` (list of records)."""
    path = Path(path)
    try:
        records = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SourceError(f"taxonomy {path}: cannot read ({exc})") from None
    if not isinstance(records, list):
        raise SourceError(f"taxonomy {path}: expected a list of records, got {type(records).__name__}")
    out = {}
    for rec in records:
        if isinstance(rec, Mapping) and "synsetId" in rec and "name" in rec:
            out[str(rec["synsetId"]).zfill(8)] = str(rec["name"])
    return out


def _short_name(full_name: str) -> str:
    return full_name.split(",")[0].strip()


def synset_name(synset: str, taxonomy: Mapping[str, str] | None = None) -> str:
    """Human-readable category of a synset: taxonomy's first word, else the built-in table, else the id."""
    if taxonomy and synset in taxonomy:
        return _short_name(taxonomy[synset])
    return SYNSET_NAMES.get(synset, synset)


def shapenet_synset(category: str) -> str:
    """Synset id of a category name, alias or id (built-in table); ValueError if unknown."""
    c = category.strip().lower()
    if _SYNSET_RE.match(c):
        return c
    c = CATEGORY_ALIASES.get(c, c)
    for s, n in SYNSET_NAMES.items():
        if n == c:
            return s
    raise SourceError(f"unknown ShapeNet category {category!r}; known: {sorted(SYNSET_NAMES.values())}")


def _synset_matchers(synset: str, taxonomy: Mapping[str, str] | None) -> set[str]:
    names = {synset}
    if synset in SYNSET_NAMES:
        names.add(SYNSET_NAMES[synset])
    if taxonomy and synset in taxonomy:
        names |= {w.strip().lower() for w in taxonomy[synset].split(",") if w.strip()}
    return names


def _wanted_synsets(categories, taxonomy) -> set[str] | None:
    if categories is None:
        return None
    if isinstance(categories, str):
        categories = [categories]
    wanted = set()
    for c in categories:
        c0 = str(c).strip().lower()
        c1 = CATEGORY_ALIASES.get(c0, c0)
        found = {s for s in set(SYNSET_NAMES) | set(taxonomy or {}) if {c0, c1} & _synset_matchers(s, taxonomy)}
        if not found and _SYNSET_RE.match(c0):
            found = {c0}
        if not found:
            raise SourceError(
                f"categories: unknown ShapeNet category {c!r} (give a name such as 'chair' or a synset id)"
            )
        wanted |= found
    return wanted


#: Where each ShapeNetCore version keeps a model's mesh inside its folder
#: ``<synset>/<id>``, in the order ``version="auto"`` tries them. The model
#: folder is the model's root (v2's MTL refers to ``../images/``).
SHAPENET_LAYOUTS: dict[str, tuple[str, ...]] = {"v2": ("models", "model_normalized.obj"), "v1": ("model.obj",)}


def _shapenet_mesh(model_dir: Path, version: str) -> tuple[Path, str] | None:
    for ver, rel in SHAPENET_LAYOUTS.items():
        if version in ("auto", ver) and model_dir.joinpath(*rel).is_file():
            return model_dir.joinpath(*rel), ver
    return None


def _shapenet_ref(model_dir: Path, mesh: Path, version: str, category: str, split: str) -> ModelRef:
    """The ref of one ShapeNet model: key ``<synset>/<id>``, root the model folder."""
    synset = model_dir.parent.name
    return ModelRef(key=f"{synset}/{model_dir.name}", category=category, split=split, path=str(mesh),
                    root=str(model_dir), synset=synset, extra=make_extra(model_id=model_dir.name, version=version))


def shapenet_model_dir(mesh_path: str | os.PathLike) -> tuple[Path, str] | None:
    """(model folder ``<synset>/<id>``, version) when ``mesh_path`` is a ShapeNetCore
    model file in its own layout (:data:`SHAPENET_LAYOUTS`, synset an 8-digit id), else None."""
    p = Path(os.path.abspath(mesh_path))
    for ver, rel in SHAPENET_LAYOUTS.items():
        model_dir = p
        for _ in rel:
            model_dir = model_dir.parent
        if model_dir.joinpath(*rel) == p and _SYNSET_RE.match(model_dir.parent.name) and model_dir.name:
            return model_dir, ver
    return None


def list_shapenet(
    root: str | os.PathLike,
    categories: Iterable[str] | str | None = None,
    denylist: Iterable[str] | str | os.PathLike | None = None,
    version: str = "auto",
    *,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = DEFAULT_VAL_FRACTION,
    split_overrides: Mapping[str, str] | str | os.PathLike | None = None,
    test_only: Iterable[str] = (),
    skipped: list | None = None,
) -> list[ModelRef]:
    """Models of a ShapeNetCore v1 or v2 folder, sorted by key.

    Args:
        root: the folder holding ``<synset>/`` folders (and maybe ``taxonomy.json``).
        categories: names (``"chair"``, aliases such as ``"monitor"``, words of
            taxonomy names) or synset ids to keep; None keeps every synset found.
        denylist: keys to skip (iterable or text file), added to :data:`BUILTIN_DENYLIST`.
        version: ``"auto"`` (per model: v2 layout if present, else v1), ``"v1"`` or ``"v2"``.
        test_fraction, val_fraction: the hash split (:mod:`.splits`).
        split_overrides: ``{key: split}`` or a split CSV file (:func:`load_split_file`).
        test_only: categories (names or synsets) whose models are all ``test``.
        skipped: if given, ``(path, reason)`` is appended for each model folder
            without a mesh and each requested category that is missing.

    Returns:
        ModelRefs with ``key = "<synset>/<model_id>"``, ``path`` the OBJ, ``root``
        the model folder, ``extra = (("model_id", id), ("version", "v1"|"v2"))``.
    """
    root = Path(root)
    if version not in ("auto", "v1", "v2"):
        raise SourceError(f"version must be 'auto', 'v1' or 'v2', got {version!r}")
    if not root.is_dir():
        raise SourceError(f"ShapeNet root {root} is not a folder")
    _check_fractions(test_fraction, val_fraction)
    taxonomy = read_taxonomy(root / "taxonomy.json") if (root / "taxonomy.json").is_file() else None
    wanted = _wanted_synsets(categories, taxonomy)
    test_synsets = _wanted_synsets(list(test_only), taxonomy) or set()
    deny = resolve_denylist(denylist)
    overrides = _overrides(split_overrides)

    present = set()
    refs = []
    for synset_dir in sorted(root.iterdir()):
        name = synset_dir.name
        if not synset_dir.is_dir():
            if _SYNSET_RE.match(synset_dir.stem) and synset_dir.suffix.lower() in (".zip", ".tar", ".gz"):
                _skip(skipped, synset_dir, "archive: extract it first")
            continue
        if not _SYNSET_RE.match(name):
            logger.debug("not a synset folder: %s", synset_dir)
            continue
        if wanted is not None and name not in wanted:
            continue
        present.add(name)
        category = synset_name(name, taxonomy)
        for model_dir in sorted(synset_dir.iterdir()):
            if not model_dir.is_dir() or model_dir.name.startswith("."):
                continue
            key = f"{name}/{model_dir.name}"
            if key in deny:
                logger.info("denylisted: %s", key)
                continue
            found = _shapenet_mesh(model_dir, version)
            if found is None:
                want = {"auto": "models/model_normalized.obj or model.obj", "v1": "model.obj",
                        "v2": "models/model_normalized.obj"}[version]
                _skip(skipped, model_dir, f"no mesh file ({want})")
                continue
            mesh, ver = found
            split = listed_split(key, name, overrides, test_synsets, test_fraction, val_fraction)
            refs.append(_shapenet_ref(model_dir, mesh, ver, category, split))
    for s in sorted((wanted or set()) - present):
        if s in SYNSET_NAMES or (taxonomy and s in taxonomy):
            _skip(skipped, root / s, f"requested category {synset_name(s, taxonomy)!r} ({s}) not found")
    refs.sort(key=lambda r: r.key)
    return refs
