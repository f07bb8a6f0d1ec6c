"""Model sources: what a dataset is built from, as a sorted list of :class:`ModelRef`.

Sources
    * ShapeNetCore v1 (``<root>/<synset>/<id>/model.obj``) and v2
      (``<root>/<synset>/<id>/models/model_normalized.obj``, textures in
      ``<root>/<synset>/<id>/images/``, referenced as ``../images/...`` from the
      MTL), detected per model, with or without ``taxonomy.json``:
      :func:`list_shapenet`.
    * A folder of meshes (obj, ply, off, glb, gltf, stl), the category taken from
      each file's parent folder or fixed: :func:`list_folder`.
    * The procedural shape library (``datagen.procedural.make_shape(category,
      index, seed)``); only references are listed here: :func:`list_procedural`.
    * Pix3D (``pix3d.json``), one reference per real image: :func:`list_pix3d`.

Split rule (the same everywhere; ``data_manifest.yaml`` repeats it)
    Each model has a number ``u`` in [0, 1) computed from its key alone::

        u = int(sha256(key.encode("utf-8")).hexdigest()[:8], 16) / 2**32

    where ``key`` is ``"<synset>/<model_id>"`` for ShapeNet, the relative path
    for a folder and ``"procedural/<category>/<index>"`` for procedural shapes.
    A model is ``test`` iff ``u < test_fraction`` (default 0.2, the paper's
    80/20 split), ``val`` iff ``test_fraction <= u < test_fraction +
    val_fraction`` (default ``val_fraction`` 0, so val is carved from train),
    and ``train`` otherwise. The split of a model therefore depends only on its
    own key: not on listing order, not on which other models exist, not on the
    machine. An explicit override (:func:`load_split_file`, e.g. ShapeNet's
    official ``all.csv`` with columns ``id, synsetId, subSynsetId, modelId,
    split``) wins over the rule for the keys it names.

    Procedural categories are small and of fixed size, so there the split is
    chosen by rank instead: within a category of ``n`` models, the models are
    ordered by ``u`` (ties by index); the first ``n_test = round(n *
    test_fraction)`` are test, the next ``n_val = round(n * val_fraction)`` are
    val, the rest train, with ``n_test`` clamped to [1, n - 1] when ``n >= 2`` so
    that every category has at least one train and one test model (``n_val`` is
    then reduced if it would leave no train model). Categories named in
    ``test_only`` (unseen categories) are all test.

Denylist
    Keys to skip: :data:`BUILTIN_DENYLIST` (models known to be broken) plus any
    set or text file given (one key per line, ``#`` starts a comment).

Catalogue
    ``data_manifest.yaml`` at the top of the repository lists the datasets that
    can be built. :func:`load_catalogue` reads it with ``yaml.safe_load`` (Python
    object tags are refused) and validates it; :func:`catalogue_entry` returns
    one dataset's entry with the catalogue's defaults filled in;
    :func:`resolve_source` turns an entry into its list of model references.

This module needs neither torch nor Mitsuba.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import expected
from .mitsuba_render import DEFAULT_SAMPLER, check_sampler

logger = logging.getLogger(__name__)

#: Valid split names.
SPLITS = ("train", "val", "test")
#: Default fraction of each category that goes to the test split (paper: 80/20).
DEFAULT_TEST_FRACTION = 0.2
#: Default fraction that goes to val (carved from train).
DEFAULT_VAL_FRACTION = 0.0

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

#: Pix3D categories that are among the 13 training categories.
PIX3D_SEEN: tuple[str, ...] = ("chair", "sofa", "table")
#: Pix3D categories never trained on.
PIX3D_UNSEEN: tuple[str, ...] = ("bed", "bookcase", "desk", "misc", "tool", "wardrobe")

#: Keys of models known to be unusable (broken meshes or textures). Merged with
#: any denylist given to the listing functions.
BUILTIN_DENYLIST: frozenset[str] = frozenset()

#: Mesh file extensions a folder source picks up (lower case, no dot).
MESH_EXTENSIONS = ("obj", "ply", "off", "glb", "gltf", "stl")
#: Known source types of catalogue entries.
SOURCE_TYPES = ("procedural", "shapenet", "folder", "pix3d")
#: Render settings every catalogue entry must define (after defaults).
RENDER_KEYS = ("views", "resolution", "spp", "points", "U", "elevation_range", "shard_size", "seed")

_SYNSET_RE = re.compile(r"^\d{8}$")
_DEFAULT_CATALOGUE = Path(__file__).resolve().parent.parent / "data_manifest.yaml"


@expected
class CatalogueError(ValueError):
    """The dataset catalogue (data_manifest.yaml) is unreadable or invalid."""


@expected
class SourceError(ValueError):
    """A source listing (ShapeNet, folder, Pix3D, split file, denylist) or its settings are unusable."""


# --------------------------------------------------------------------------- refs


def _freeze(value: Any) -> Any:
    """Lists/tuples -> tuples, mappings -> sorted tuples of pairs, recursively."""
    if isinstance(value, Mapping):
        return tuple(sorted((str(k), _freeze(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: Any) -> Any:
    """Tuples -> lists, recursively (plain data for YAML/JSON)."""
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


def make_extra(**items: Any) -> tuple[tuple[str, Any], ...]:
    """Hashable ``extra`` for a :class:`ModelRef`: sorted (name, value) pairs, lists as tuples."""
    return tuple(sorted((k, _freeze(v)) for k, v in items.items()))


@dataclass(frozen=True)
class ModelRef:
    """One model (or, for Pix3D, one image of a model) a dataset is built from.

    Attributes:
        key: stable id, unique in a dataset: ``"<synset>/<model_id>"`` (ShapeNet),
            ``"procedural/<category>/<index>"``, ``"pix3d/<category>/<model
            name>/<image stem>"`` or the path relative to a folder source's root.
        category: human-readable category name.
        split: ``"train"``, ``"val"`` or ``"test"``.
        path: absolute path of the mesh file; None for procedural shapes.
        root: folder the mesh may read textures from (ShapeNet: the model folder
            ``<synset>/<id>``, since v2's MTL references ``../images/``); None for
            procedural shapes.
        synset: ShapeNet synset id or None.
        extra: sorted tuple of (name, value) pairs, values hashable plain data
            (see :func:`make_extra`); read with :meth:`get`.
    """

    key: str
    category: str
    split: str
    path: str | None = None
    root: str | None = None
    synset: str | None = None
    extra: tuple[tuple[str, Any], ...] = field(default=())

    def __post_init__(self):
        if not isinstance(self.key, str) or not self.key:
            raise SourceError(f"ModelRef.key must be a non-empty string, got {self.key!r}")
        if self.split not in SPLITS:
            raise SourceError(f"ModelRef {self.key}: split must be one of {SPLITS}, got {self.split!r}")
        if not isinstance(self.category, str) or not self.category:
            raise SourceError(f"ModelRef {self.key}: category must be a non-empty string")
        extra = self.extra
        if isinstance(extra, Mapping):
            extra = make_extra(**extra)
        else:
            extra = tuple(sorted((str(k), _freeze(v)) for k, v in extra))
        try:
            hash(extra)
        except TypeError as exc:
            raise SourceError(f"ModelRef {self.key}: extra values must be hashable plain data ({exc})") from None
        object.__setattr__(self, "extra", extra)

    def get(self, name: str, default: Any = None) -> Any:
        """Value of ``extra[name]`` (tuples for lists), or ``default``."""
        for k, v in self.extra:
            if k == name:
                return v
        return default

    def extra_dict(self) -> dict[str, Any]:
        """``extra`` as a dict of plain data (lists, not tuples)."""
        return {k: _thaw(v) for k, v in self.extra}

    def to_dict(self) -> dict[str, Any]:
        """Plain data (for manifests and for passing to worker processes)."""
        return {
            "key": self.key,
            "category": self.category,
            "split": self.split,
            "path": self.path,
            "root": self.root,
            "synset": self.synset,
            "extra": self.extra_dict(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ModelRef":
        """Inverse of :meth:`to_dict`."""
        return cls(
            key=d["key"],
            category=d["category"],
            split=d["split"],
            path=d.get("path"),
            root=d.get("root"),
            synset=d.get("synset"),
            extra=make_extra(**(d.get("extra") or {})),
        )


# -------------------------------------------------------------------------- split


def split_value(key: str) -> float:
    """The split number ``u`` in [0, 1) of a key: ``int(sha256(key)[:8 hex], 16) / 2**32``."""
    digest = hashlib.sha256(key.encode("utf-8", "surrogateescape")).hexdigest()
    return int(digest[:8], 16) / 2**32


def _check_fractions(test_fraction: float, val_fraction: float) -> None:
    if not (0.0 <= test_fraction <= 1.0) or not (0.0 <= val_fraction <= 1.0):
        raise SourceError(
            f"test_fraction and val_fraction must lie in [0, 1], got {test_fraction}, {val_fraction}"
        )
    if test_fraction + val_fraction > 1.0:
        raise SourceError(f"test_fraction + val_fraction must be <= 1, got {test_fraction + val_fraction}")


def split_of(
    key: str,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = DEFAULT_VAL_FRACTION,
) -> str:
    """Split of one model by the hash rule (module docstring): depends on ``key`` alone."""
    _check_fractions(test_fraction, val_fraction)
    u = split_value(key)
    if u < test_fraction:
        return "test"
    if u < test_fraction + val_fraction:
        return "val"
    return "train"


def load_split_file(path: str | os.PathLike) -> dict[str, str]:
    """Split overrides from a CSV file: ``{key: split}``.

    Accepted headers: ShapeNet's official split (``id, synsetId, subSynsetId,
    modelId, split``; ``synsetId`` may have lost its leading zero, as in the
    published ``all.csv``), or ``key, split``. Split values must be train, val
    or test.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise SourceError(f"split file {path}: cannot read ({exc})") from None
    out: dict[str, str] = {}
    for i, row in enumerate(rows, start=2):
        row = {(k or "").strip(): (v or "").strip() for k, v in row.items()}
        if "key" in row and row["key"]:
            key = row["key"]
        elif row.get("synsetId") and row.get("modelId"):
            key = f"{row['synsetId'].zfill(8)}/{row['modelId']}"
        else:
            raise SourceError(f"split file {path}, line {i}: needs columns 'key' or 'synsetId' and 'modelId'")
        split = row.get("split", "")
        if split not in SPLITS:
            raise SourceError(f"split file {path}, line {i}: split must be one of {SPLITS}, got {split!r}")
        out[key] = split
    return out


def _overrides(split_overrides: Mapping[str, str] | str | os.PathLike | None) -> dict[str, str]:
    if split_overrides is None:
        return {}
    if isinstance(split_overrides, (str, os.PathLike)):
        return load_split_file(split_overrides)
    bad = {k: v for k, v in split_overrides.items() if v not in SPLITS}
    if bad:
        raise SourceError(f"split_overrides: splits must be one of {SPLITS}, got {bad}")
    return dict(split_overrides)


# ----------------------------------------------------------------------- denylist


def load_denylist(path: str | os.PathLike) -> frozenset[str]:
    """Keys from a text file: one key per line; ``#`` starts a comment; blank lines ignored."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SourceError(f"denylist {path}: cannot read ({exc})") from None
    keys = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            keys.add(line)
    return frozenset(keys)


def resolve_denylist(
    denylist: Iterable[str] | str | os.PathLike | None = None, use_builtin: bool = True
) -> frozenset[str]:
    """The set of keys to skip: :data:`BUILTIN_DENYLIST` plus a file path or an iterable of keys."""
    keys: set[str] = set(BUILTIN_DENYLIST) if use_builtin else set()
    if denylist is None:
        pass
    elif isinstance(denylist, (str, os.PathLike)):
        keys |= load_denylist(denylist)
    else:
        keys |= {str(k).strip() for k in denylist}
    return frozenset(keys)


# ----------------------------------------------------------------------- ShapeNet


def _skip(skipped: list | None, path: str | os.PathLike, reason: str) -> None:
    logger.warning("skipping %s: %s", path, reason)
    if skipped is not None:
        skipped.append((str(path), reason))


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


def model_ref_for_file(path: str | os.PathLike, root: str | os.PathLike | None = None,
                       split: str = "test") -> ModelRef:
    """The ref of one mesh file given on its own (``datagen render``), by the build's rules.

    * ``root`` given: the model may read from ``root`` (which must hold the file),
      key = the path relative to it, category = the file's folder name (``root``'s
      own name for a file directly in it), as for a folder source.
    * a ShapeNetCore v1 / v2 model file (:func:`shapenet_model_dir`): root the model
      folder, key ``<synset>/<id>``, category the synset's name (``taxonomy.json`` of
      the ShapeNet root if present, else the built-in table), as :func:`list_shapenet`.
    * a ModelNet file (``<category>/train|test/<category>_NNNN.off``): root the file's
      folder, key ``<category>/<file name>``, category the folder above ``train``/``test``,
      split that folder's name.
    * otherwise: root the file's folder, key the file name, category the folder's name.
    """
    p = Path(os.path.abspath(path))
    if root is not None:
        r = Path(os.path.abspath(root))
        if not r.is_dir():
            raise SourceError(f"--root {r}: not a folder")
        try:
            rel = p.relative_to(r)
        except ValueError:
            raise SourceError(f"{p}: not inside --root {r}") from None
        cat = p.parent.name if p.parent != r else r.name
        return ModelRef(key=rel.as_posix(), category=cat or "model", split=split, path=str(p), root=str(r))
    found = shapenet_model_dir(p)
    if found is not None:
        model_dir, ver = found
        tax_file = model_dir.parent.parent / "taxonomy.json"
        taxonomy = read_taxonomy(tax_file) if tax_file.is_file() else None
        return _shapenet_ref(model_dir, p, ver, synset_name(model_dir.parent.name, taxonomy), split)
    if p.parent.name in ("train", "test") and p.suffix.lower() == ".off" and p.name.startswith(p.parent.parent.name + "_"):
        cat = p.parent.parent.name
        return ModelRef(key=f"{cat}/{p.name}", category=cat, split=p.parent.name, path=str(p), root=str(p.parent))
    return ModelRef(key=p.name, category=p.parent.name or "model", split=split, path=str(p), root=str(p.parent))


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
        test_fraction, val_fraction: the hash split (module docstring).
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
            if key in overrides:
                split = overrides[key]
            elif name in test_synsets:
                split = "test"
            else:
                split = split_of(key, test_fraction, val_fraction)
            refs.append(_shapenet_ref(model_dir, mesh, ver, category, split))
    for s in sorted((wanted or set()) - present):
        if s in SYNSET_NAMES or (taxonomy and s in taxonomy):
            _skip(skipped, root / s, f"requested category {synset_name(s, taxonomy)!r} ({s}) not found")
    refs.sort(key=lambda r: r.key)
    return refs


# ------------------------------------------------------------------------- folder


def list_folder(
    root: str | os.PathLike,
    extensions: Iterable[str] = MESH_EXTENSIONS,
    category: str | None = None,
    *,
    categories: Iterable[str] | str | None = None,
    denylist: Iterable[str] | str | os.PathLike | None = None,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = DEFAULT_VAL_FRACTION,
    split_overrides: Mapping[str, str] | str | os.PathLike | None = None,
    test_only: Iterable[str] = (),
) -> list[ModelRef]:
    """Mesh files under ``root`` (recursively), sorted by key.

    Args:
        root: folder to search; hidden files and folders are ignored.
        extensions: file extensions (case-insensitive, without dot).
        category: fixed category name for every file; None takes the name of
            each file's immediate parent folder.
        categories: keep only these categories (None keeps all).
        denylist, test_fraction, val_fraction, split_overrides, test_only: as
            in :func:`list_shapenet`; keys are paths relative to ``root``
            (POSIX separators), the hash split applies to them.

    Returns:
        ModelRefs with ``path`` the file, ``root`` its folder, ``synset`` None.
    """
    root = Path(root)
    if not root.is_dir():
        raise SourceError(f"folder source {root} is not a folder")
    _check_fractions(test_fraction, val_fraction)
    exts = {e.lower().lstrip(".") for e in extensions}
    if not exts:
        raise SourceError("extensions: give at least one mesh file extension")
    keep = None if categories is None else ({categories} if isinstance(categories, str) else set(categories))
    test_cats = set(test_only)
    deny = resolve_denylist(denylist)
    overrides = _overrides(split_overrides)
    refs = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for fname in sorted(filenames):
            if fname.startswith(".") or "." not in fname or fname.rsplit(".", 1)[-1].lower() not in exts:
                continue
            p = Path(dirpath) / fname
            key = p.relative_to(root).as_posix()
            if key in deny:
                continue
            cat = category if category is not None else (p.parent.name if p.parent != root else root.name)
            if keep is not None and cat not in keep:
                continue
            if key in overrides:
                split = overrides[key]
            elif cat in test_cats:
                split = "test"
            else:
                split = split_of(key, test_fraction, val_fraction)
            refs.append(ModelRef(key=key, category=cat, split=split, path=str(p), root=str(p.parent)))
    refs.sort(key=lambda r: r.key)
    return refs


# --------------------------------------------------------------------- procedural


def _rank_splits(keys: list[str], test_fraction: float, val_fraction: float) -> list[str]:
    n = len(keys)
    if n == 0:
        return []
    n_test = int(round(n * test_fraction))
    n_val = int(round(n * val_fraction))
    if n >= 2:
        n_test = min(max(n_test, 1), n - 1)
    n_val = max(0, min(n_val, n - n_test - (1 if n >= 2 else 0)))
    order = sorted(range(n), key=lambda i: (split_value(keys[i]), i))
    out = ["train"] * n
    for rank, i in enumerate(order):
        if rank < n_test:
            out[i] = "test"
        elif rank < n_test + n_val:
            out[i] = "val"
    return out


def list_procedural(
    categories: Iterable[str],
    per_category: int | Mapping[str, int],
    seed: int,
    *,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = DEFAULT_VAL_FRACTION,
    test_only: Iterable[str] = (),
    denylist: Iterable[str] | str | os.PathLike | None = None,
) -> list[ModelRef]:
    """References to procedural shapes ``make_shape(category, index, seed)``.

    Args:
        categories: category names (the procedural library's, e.g. :data:`PAPER_CATEGORIES`).
        per_category: models per category, one int for all or ``{category: n}``
            (a category missing from the mapping is an error).
        seed: the library seed, stored in ``extra``.
        test_fraction, val_fraction: split by hash rank within each category
            (module docstring): at least one train and one test model per
            category when it has two or more.
        test_only: categories whose models are all ``test`` (unseen categories).
        denylist: keys to skip.

    Returns:
        ModelRefs sorted by (category, index), ``key = "procedural/<category>/<index>"``,
        ``path = root = None``, ``extra = (("category", c), ("index", i), ("seed", seed))``.
    """
    if isinstance(categories, str):
        categories = [categories]
    categories = list(dict.fromkeys(categories))
    _check_fractions(test_fraction, val_fraction)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise SourceError(f"seed must be an int, got {seed!r}")
    test_cats = set(test_only)
    deny = resolve_denylist(denylist)
    refs = []
    for cat in sorted(categories):
        if isinstance(per_category, Mapping):
            if cat not in per_category:
                raise SourceError(f"per_category has no count for category {cat!r}")
            n = per_category[cat]
        else:
            n = per_category
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise SourceError(f"per_category[{cat!r}] must be a non-negative int, got {n!r}")
        keys = [f"procedural/{cat}/{i}" for i in range(n)]
        splits = ["test"] * n if cat in test_cats else _rank_splits(keys, test_fraction, val_fraction)
        for i, (key, split) in enumerate(zip(keys, splits)):
            if key in deny:
                continue
            refs.append(ModelRef(key=key, category=cat, split=split,
                                 extra=make_extra(category=cat, index=i, seed=seed)))
    return refs


# -------------------------------------------------------------------------- Pix3D

_PIX3D_REQUIRED = ("img", "category", "mask", "model", "truncated", "occluded")
_PIX3D_KEEP = ("img_size", "bbox", "focal_length", "cam_position", "inplane_rotation", "rot_mat", "trans_mat")


def _inside_root(root: Path, rel: str, where: str, field: str) -> Path:
    """``root / rel``, refused when it is absolute or leaves ``root`` (after symlinks)."""
    p = root / rel
    try:
        inside = not Path(rel).is_absolute() and p.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError):  # a symlink loop
        inside = False
    if not inside:
        raise SourceError(f"{where}: {field} path {rel!r} leaves the Pix3D root {root}; refused")
    return p


def _printable(text: str) -> str:
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace") \
        if isinstance(text, str) else repr(text)


def _pix3d_problem(root: Path, rec) -> tuple[str | None, tuple]:
    """Why a pix3d.json record cannot be used (one line) or None, and its (img, mask, model) paths."""
    if not isinstance(rec, Mapping):
        return "record is not a JSON object", ()
    lacking = [k for k in _PIX3D_REQUIRED if k not in rec]
    if lacking:
        return f"record lacks the fields {lacking}", ()
    for k in ("img", "category", "mask", "model"):
        if not isinstance(rec[k], str) or not rec[k]:
            return f"field {k!r} must be a non-empty string, got {_printable(rec[k])!r}", ()
        try:
            rec[k].encode("utf-8")
        except UnicodeEncodeError:
            return f"field {k!r} is not valid UTF-8: {_printable(rec[k])}", ()
    paths = []
    for k in ("img", "mask", "model"):
        try:
            paths.append(_inside_root(root, rec[k], "record", k))
        except SourceError:
            return f"{k} path {rec[k]!r} leaves the Pix3D root; refused", ()
    missing = [rec[k] for k, p in zip(("img", "mask", "model"), paths) if not p.is_file()]
    if missing:
        return f"missing files {missing}", ()
    from .pix3d import pose_problem

    problem = pose_problem(rec)
    if problem:
        return problem, ()
    return None, tuple(paths)


def list_pix3d(
    root: str | os.PathLike,
    categories: Iterable[str] | str | None = None,
    *,
    drop_slightly_occluded: bool = False,
    denylist: Iterable[str] | str | os.PathLike | None = None,
    skipped: list | None = None,
) -> list[ModelRef]:
    """Pix3D test images with their models, from ``<root>/pix3d.json``, sorted by key.

    Images marked ``truncated`` or ``occluded`` are dropped, following the paper
    (which follows 3D-LMNet and Pix3D's own evaluation); ``slightly_occluded``
    images are kept unless ``drop_slightly_occluded``. A record that cannot be
    used is skipped (logged, and ``(record, reason)`` appended to ``skipped``,
    one line): it lacks a required field or has one of the wrong type, a path
    that is not valid UTF-8 or leaves ``root``, a missing image, mask or model
    file, or a pose that cannot place the model in the photo
    (:func:`datagen.pix3d.pose_problem`: non-finite values, a rotation that is
    not orthonormal, the object behind the camera). What needs the pixels (a
    mask that is empty or of another size than its photo) is checked when the
    row is built, and fails that row with the reason.

    Returns:
        One ModelRef per image, split ``"test"``: ``key =
        "pix3d/<category>/<model name>/<image stem>"`` (the model name is the
        model's folder below ``model/<category>/``, plus the file stem when that
        is not ``model``), ``path`` the absolute model OBJ, ``root`` its folder,
        ``extra``: ``image``, ``mask`` (absolute paths), ``model_key``
        (``"pix3d/<category>/<model name>"``), ``seen`` (category in
        :data:`PIX3D_SEEN`), ``truncated``, ``occluded``, ``slightly_occluded``,
        ``focal_length`` (mm), ``rot_mat``, ``trans_mat`` and, where present,
        ``img_size`` (w, h), ``bbox`` (x0, y0, x1, y1 pixels), ``cam_position``,
        ``inplane_rotation`` (rad).
    """
    root = Path(root)
    jpath = root / "pix3d.json"
    try:
        # names that are not valid UTF-8 survive as surrogate escapes and refuse their own record only
        records = json.loads(jpath.read_bytes().decode("utf-8", "surrogateescape"))
    except (OSError, ValueError) as exc:
        raise SourceError(f"Pix3D index {jpath}: cannot read ({exc})") from None
    if not isinstance(records, list):
        raise SourceError(f"Pix3D index {jpath}: expected a list of records")
    known = set(PIX3D_SEEN) | set(PIX3D_UNSEEN)
    if categories is not None:
        keep = {categories} if isinstance(categories, str) else set(categories)
        unknown = keep - known
        if unknown:
            raise SourceError(f"categories: unknown Pix3D categories {sorted(unknown)}; known: {sorted(known)}")
    else:
        keep = known
    deny = resolve_denylist(denylist)
    refs = []
    seen_keys: set[str] = set()
    n_dropped = 0
    for i, rec in enumerate(records):
        where = f"{jpath} record {i}"
        if isinstance(rec, Mapping) and isinstance(rec.get("img"), str):
            where += f" ({_printable(rec['img'])})"
        if isinstance(rec, Mapping) and isinstance(rec.get("category"), str) and rec["category"] not in keep:
            continue
        if isinstance(rec, Mapping) and all(k in rec for k in _PIX3D_REQUIRED) and (
                rec["truncated"] or rec["occluded"] or (drop_slightly_occluded and rec.get("slightly_occluded"))):
            n_dropped += 1
            continue
        problem, paths = _pix3d_problem(root, rec)
        if problem:
            _skip(skipped, where, problem)
            continue
        cat = rec["category"]
        img, mask, model = paths
        mrel = Path(rec["model"])
        parts = mrel.parts
        if len(parts) >= 4 and parts[0] == "model":
            name = "/".join(parts[2:-1])
        else:
            name = mrel.parent.as_posix()
        if mrel.stem != "model":
            name = f"{name}/{mrel.stem}"
        model_key = f"pix3d/{cat}/{name}"
        key = f"{model_key}/{Path(rec['img']).stem}"
        if key in deny or model_key in deny:
            continue
        if key in seen_keys:
            _skip(skipped, where, f"duplicate image key {key}")
            continue
        seen_keys.add(key)
        info = {k: rec[k] for k in _PIX3D_KEEP if k in rec and rec[k] is not None}
        try:
            extra = make_extra(
                image=str(img),
                mask=str(mask),
                model_key=model_key,
                seen=cat in PIX3D_SEEN,
                truncated=bool(rec["truncated"]),
                occluded=bool(rec["occluded"]),
                slightly_occluded=bool(rec.get("slightly_occluded", False)),
                **info,
            )
            ref = ModelRef(key=key, category=cat, split="test", path=str(model), root=str(model.parent), extra=extra)
        except (SourceError, TypeError) as exc:
            _skip(skipped, where, f"unusable field values ({' '.join(str(exc).split())})")
            continue
        refs.append(ref)
    logger.info("Pix3D: %d images kept, %d truncated/occluded dropped, %d skipped", len(refs), n_dropped,
                len(skipped) if skipped is not None else -1)
    refs.sort(key=lambda r: r.key)
    return refs


# ---------------------------------------------------------------------- catalogue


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

    def bad(msg):
        return CatalogueError(f"{where}: dataset {name!r}: {msg}")

    if not isinstance(entry, Mapping):
        raise bad("entry must be a mapping")
    for k in ("description", "source", "categories", "splits", "render"):
        if k not in entry:
            raise bad(f"missing field {k!r}")
    if not isinstance(entry["description"], str) or not entry["description"].strip():
        raise bad("description must be a non-empty string")
    src = entry["source"]
    if not isinstance(src, Mapping):
        raise bad("source must be a mapping with a 'type'")
    if src.get("type") not in SOURCE_TYPES:
        raise bad(f"source.type must be one of {SOURCE_TYPES}, got {src.get('type')!r}")
    stype = src["type"]
    cats = entry["categories"]
    if not isinstance(cats, Mapping) or set(cats) - {"seen", "unseen"}:
        raise bad("categories must be a mapping with keys 'seen' and/or 'unseen'")
    seen, unseen = list(cats.get("seen") or []), list(cats.get("unseen") or [])
    if not seen and not unseen:
        raise bad("categories: give at least one seen or unseen category")
    if not all(isinstance(c, str) for c in seen + unseen):
        raise bad("categories must be lists of strings")
    if set(seen) & set(unseen):
        raise bad(f"categories both seen and unseen: {sorted(set(seen) & set(unseen))}")
    if stype == "procedural":
        unknown = [c for c in seen + unseen if c not in PAPER_CATEGORIES]
        if unknown:
            raise bad(f"unknown procedural categories {unknown}; known: {list(PAPER_CATEGORIES)}")
        if not _is_int(src.get("seed")):
            raise bad("source.seed must be an int")
        pc = src.get("per_category")
        if _is_int(pc):
            if pc < 0:
                raise bad("source.per_category must be >= 0")
        elif isinstance(pc, Mapping):
            if set(seen) - set(pc):
                raise bad(f"source.per_category lacks counts for {sorted(set(seen) - set(pc))}")
            if not all(_is_int(v) and v >= 0 for v in pc.values()):
                raise bad("source.per_category values must be ints >= 0")
        else:
            raise bad("source.per_category must be an int or a mapping category -> int")
        pu = src.get("per_category_unseen", pc if _is_int(pc) else None)
        lacking = [c for c in unseen if not (isinstance(pc, Mapping) and c in pc)]
        if lacking and not (_is_int(pu) and pu >= 0):
            raise bad(f"source.per_category_unseen must be an int >= 0 (no count for {lacking})")
    elif stype == "shapenet":
        for c in seen + unseen:
            try:
                shapenet_synset(c)
            except ValueError as exc:
                raise bad(str(exc)) from None
        if src.get("version", "auto") not in ("auto", "v1", "v2"):
            raise bad("source.version must be auto, v1 or v2")
    elif stype == "pix3d":
        known = set(PIX3D_SEEN) | set(PIX3D_UNSEEN)
        unknown = [c for c in seen + unseen if c not in known]
        if unknown:
            raise bad(f"unknown Pix3D categories {unknown}; known: {sorted(known)}")
    elif stype == "folder":
        exts = src.get("extensions", list(MESH_EXTENSIONS))
        if not isinstance(exts, list) or not all(isinstance(e, str) for e in exts) or not exts:
            raise bad("source.extensions must be a list of file extensions")
    for k in ("root", "denylist", "split_file"):
        if src.get(k) is not None and not isinstance(src[k], str):
            raise bad(f"source.{k} must be a path string or null")
    if "strict_materials" in entry and not isinstance(entry["strict_materials"], bool):
        raise bad(f"strict_materials must be true or false, got {entry['strict_materials']!r}")
    limit = entry.get("limit")
    if limit is not None and not (_is_int(limit) and limit > 0) and not (
        isinstance(limit, Mapping) and all(_is_int(v) and v > 0 for v in limit.values())
    ):
        raise bad("limit must be a positive int or a mapping category -> positive int")
    sp = entry["splits"]
    if not isinstance(sp, Mapping) or sp.get("rule") not in ("sha256", "fixed-test"):
        raise bad("splits.rule must be 'sha256' (hash split) or 'fixed-test' (every model test)")
    tf, vf = sp.get("test_fraction", DEFAULT_TEST_FRACTION), sp.get("val_fraction", DEFAULT_VAL_FRACTION)
    try:
        _check_fractions(float(tf), float(vf))
    except (TypeError, ValueError) as exc:
        raise bad(f"splits: {exc}") from None
    if sp.get("unseen", "test") not in ("test", "sha256"):
        raise bad("splits.unseen must be 'test' (all unseen models are test) or 'sha256'")
    r = entry["render"]
    if not isinstance(r, Mapping):
        raise bad("render must be a mapping")
    for k in RENDER_KEYS:
        if k not in r:
            raise bad(f"render.{k} is missing")
    for k in ("views", "resolution", "spp", "points", "U", "shard_size"):
        if not (_is_int(r[k]) and r[k] > 0):
            raise bad(f"render.{k} must be a positive int, got {r[k]!r}")
    if not (_is_int(r["seed"]) and r["seed"] >= 0):
        raise bad(f"render.seed must be an int >= 0, got {r['seed']!r}")
    er = r["elevation_range"]
    if not (
        isinstance(er, list) and len(er) == 2 and all(isinstance(x, (int, float)) for x in er)
        and -90 <= er[0] < er[1] <= 90
    ):
        raise bad(f"render.elevation_range must be [lo, hi] degrees with -90 <= lo < hi <= 90, got {er!r}")
    if "gt_method" in r and not isinstance(r["gt_method"], str):
        raise bad("render.gt_method must be a string")
    try:
        check_sampler(r.get("sampler", DEFAULT_SAMPLER), r["spp"])
    except ValueError as e:
        raise bad(f"render: {e}") from None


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
                               test_only=test_only, denylist=denylist)
    elif stype == "shapenet":
        refs = list_shapenet(root, seen + unseen, denylist, src.get("version", "auto"), test_fraction=tf,
                             val_fraction=vf, split_overrides=split_file, test_only=test_only, skipped=skipped)
    elif stype == "folder":
        refs = list_folder(root, src.get("extensions", MESH_EXTENSIONS), src.get("category"),
                           categories=seen + unseen, denylist=denylist, test_fraction=tf, val_fraction=vf,
                           split_overrides=split_file, test_only=test_only)
    else:
        refs = list_pix3d(root, seen + unseen, drop_slightly_occluded=bool(src.get("drop_slightly_occluded")),
                          denylist=denylist, skipped=skipped)
    refs = apply_limit(refs, entry.get("limit"))
    if not refs:
        logger.warning("dataset %r: the source lists no models", name)
    return refs


def _check_procedural_names(categories: list[str], name: str) -> None:
    """If the procedural library is importable, check that it knows every category."""
    try:
        from datagen import procedural  # noqa: PLC0415 (optional module)
    except ImportError:
        return
    known = getattr(procedural, "CATEGORIES", None)
    if known is None:
        return
    unknown = [c for c in categories if c not in known]
    if unknown:
        raise SourceError(f"dataset {name!r}: procedural library has no categories {unknown}; it has {list(known)}")


def summarise(refs: Iterable[ModelRef]) -> dict[str, dict[str, int]]:
    """``{category: {split: count}}`` of a list of refs (for logs and manifests)."""
    out: dict[str, dict[str, int]] = {}
    for r in refs:
        d = out.setdefault(r.category, {s: 0 for s in SPLITS})
        d[r.split] += 1
    return dict(sorted(out.items()))


__all__ = [
    "BUILTIN_DENYLIST", "CATEGORY_ALIASES", "CatalogueError", "MESH_EXTENSIONS", "ModelRef",
    "PAPER_CATEGORIES", "PIX3D_SEEN", "PIX3D_UNSEEN", "RENDER_KEYS", "SHAPENET_SEEN", "SHAPENET_UNSEEN",
    "SOURCE_TYPES", "SPLITS", "SYNSET_NAMES", "apply_limit", "catalogue_entry", "list_folder",
    "list_pix3d", "list_procedural", "list_shapenet", "load_catalogue", "load_denylist",
    "load_split_file", "make_extra", "model_ref_for_file", "read_taxonomy", "resolve_denylist", "resolve_source",
    "shapenet_model_dir",
    "shapenet_synset", "split_of", "split_value", "summarise", "synset_name", "validate_entry",
]
