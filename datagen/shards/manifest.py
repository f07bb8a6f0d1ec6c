"""The dataset folder: ``manifest.yaml`` as one typed model, and the leftovers of killed runs.

Every manifest is one of two models: :class:`ModelManifest` (model builds: ``build``,
``render``, Pix3D photo builds) and :class:`Stage2Manifest` (``recon stage2``, ``kind: stage2``).
Writers build one and write it through :func:`write_manifest`; readers get one from
:func:`read_manifest`, which checks the schema version first (:func:`_check_version`: a folder
of an earlier schema is refused in one line naming the command that rebuilds it) and then
validates the fields. A malformed manifest is a :class:`~.schema.ShardError` of one line naming
the file, the field and the problem.

The models are pydantic (v2) models rather than msgspec structs: pydantic keeps the keys a
model does not declare (``extra="allow"``: manifests of other writers and keys added later
still read) and knows which fields were given (``model_fields_set``); with the order of the keys
kept (:class:`_Part`), the YAML written is exactly the data the writer gave, in its order, and
a manifest read and written again is the same file. msgspec drops unknown fields and has no
notion of a field left unset. Its errors name
the field's location, which :func:`_one_line` turns into one line.

Readers that handle a manifest as plain data use :meth:`_Part.plain` or the mapping
methods (``m["shards"]``, ``m.get("name")``), which read that same data."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from common.files import TMP_PREFIX, atomic_write, remove_temporaries
from .schema import MANIFEST, PARTIAL_SUFFIX, SCHEMA_VERSION, STAGE2_SCHEMA_VERSION, ShardError
from .writer import _fsync_dir

log = logging.getLogger(__package__)


class _Part(BaseModel):
    """A part of a manifest: fields checked strictly (no text for numbers), other keys kept, and
    the keys given back in the order of the data it was made from."""

    model_config = ConfigDict(extra="allow", strict=True)
    _order: tuple = PrivateAttr(default=())

    @model_validator(mode="wrap")
    @classmethod
    def _keep_order(cls, data, handler):
        made = handler(data)
        if isinstance(data, dict):
            made._order = tuple(data)
        return made

    def plain(self) -> dict:
        """The data as plain YAML data: the keys given (declared or not), in their order, the
        values the model holds (not copies: a list two keys share stays one list, which
        ``yaml.safe_dump`` writes once with an alias, as it does for the writer's data)."""
        declared = type(self).model_fields
        names = [n for n in declared if n in self.model_fields_set]
        names += [k for k in (self.__pydantic_extra__ or {}) if k not in declared]
        rank = {k: i for i, k in enumerate(self._order)}
        names.sort(key=lambda k: rank.get(k, len(rank)))
        return {k: _plain(getattr(self, k)) for k in names}

    def __getitem__(self, key: str):
        return self.plain()[key]

    def get(self, key: str, default=None):
        return self.plain().get(key, default)

    def __contains__(self, key: str) -> bool:
        return key in self.plain()


def _plain(value):
    """A field's value as plain data: parts as their :meth:`_Part.plain`, anything else as it is."""
    if isinstance(value, _Part):
        return value.plain()
    if isinstance(value, list) and any(isinstance(v, _Part) for v in value):
        return [_plain(v) for v in value]
    if isinstance(value, dict) and any(isinstance(v, _Part) for v in value.values()):
        return {k: _plain(v) for k, v in value.items()}
    return value


class ShardEntry(_Part):
    """One shard of the folder: its file name, rows, whole-file sha256 and size."""

    file: str
    rows: int = Field(ge=0)
    sha256: str | None = None
    bytes: int | None = Field(default=None, ge=0)


class KeyReason(_Part):
    """A model and why: a failure, or a degraded model (a default material stands in)."""

    key: str
    reason: str


class Skipped(_Part):
    """A source record the listing refused (Pix3D: bad fields, files or poses)."""

    record: str
    reason: str


class BuildConfig(_Part):
    """``config``: the render block, the build seed and shard size, ``strict_materials`` and,
    for Pix3D photo builds, ``photo``."""

    render: dict[str, Any] | None = None
    seed: int | None = None
    shard_size: int | None = Field(default=None, ge=1)
    strict_materials: bool = False
    photo: dict[str, Any] | None = None


class _Manifest(_Part):
    schema_version: int


class ModelManifest(_Manifest):
    """The manifest of a model build (``build``, ``render``, Pix3D photo builds): one row per model."""

    package_version: str | None = None
    name: str | None = None
    description: str | None = None
    complete: bool = False
    config: BuildConfig = Field(default_factory=BuildConfig)
    conventions: Any = None
    source: dict[str, Any] = Field(default_factory=dict)
    categories: Any = None
    counts: dict[str, dict[str, int]] = Field(default_factory=dict)
    mitsuba: dict[str, Any] = Field(default_factory=dict)
    compression: dict[str, Any] = Field(default_factory=dict)
    shards_planned: int | None = Field(default=None, ge=0)
    shards: list[ShardEntry]
    failures: list[KeyReason] = Field(default_factory=list)
    degraded: list[KeyReason] = Field(default_factory=list)
    raycast_agreement: dict[str, Any] = Field(default_factory=dict)
    skipped: list[Skipped] = Field(default_factory=list)
    pix3d_images: dict[str, Any] | None = None

    kind: Literal["model"] = "model"


class Stage2Failure(_Part):
    """A source row ``recon stage2`` could not read."""

    row: int
    key: str | None
    reason: str


class Stage2Manifest(_Manifest):
    """The manifest of a stage-2 folder (``recon stage2``): one row per (model, input view)."""

    stage2_schema_version: int | None = None
    kind: Literal["stage2"]
    package_version: str | None = None
    source: dict[str, Any] = Field(default_factory=dict)
    config: dict[str, Any] = Field(default_factory=dict)
    layout: str | None = None
    columns: dict[str, str] = Field(default_factory=dict)
    categories: Any = None
    conventions: Any = None
    rows: dict[str, int] = Field(default_factory=dict)
    gap: dict[str, Any] = Field(default_factory=dict)
    shards: list[ShardEntry]
    compression: dict[str, Any] = Field(default_factory=dict)
    failures: list[Stage2Failure] = Field(default_factory=list)


Manifest = ModelManifest | Stage2Manifest


def _where(loc) -> str:
    """A pydantic error location as a field path: ``shards[0].rows``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _one_line(path, e: ValidationError) -> str:
    """The first problem of ``e`` as one line naming ``path`` and the field (and how many more)."""
    errors = e.errors(include_url=False)
    first = errors[0]
    got = ""
    if first["type"] != "missing":
        got = repr(first.get("input"))
        got = f" (got {got[:60]}{'...' if len(got) > 60 else ''})"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    msg = " ".join(str(first["msg"]).split())
    return f"{path}: field {_where(first['loc'])}: {msg}{got}{more}"


def make_manifest_model(data: dict, path=MANIFEST) -> Manifest:
    """``data`` (plain manifest data) as its model; ShardError of one line naming ``path`` when invalid."""
    cls = Stage2Manifest if isinstance(data, dict) and data.get("kind") == "stage2" else ModelManifest
    try:
        return cls.model_validate(data)
    except ValidationError as e:
        raise ShardError(_one_line(path, e)) from None


def write_manifest(folder: str | os.PathLike, manifest: Manifest | dict) -> Path:
    """Write ``manifest.yaml`` atomically with ``yaml.safe_dump`` of the model's data (a dict is
    validated into its model first)."""
    folder = Path(folder)
    if not isinstance(manifest, _Manifest):
        manifest = make_manifest_model(manifest, folder / MANIFEST)
    text = yaml.safe_dump(manifest.plain(), sort_keys=False, allow_unicode=True)
    path = atomic_write(folder / MANIFEST, text)
    _fsync_dir(folder)
    return path


def load_yaml(path: str | os.PathLike) -> dict:
    """Load a YAML file with ``safe_load``; a Python object tag or bad YAML raises ShardError naming the file."""
    path = Path(path)
    try:
        with open(path, "r", encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except FileNotFoundError as e:
        raise ShardError(f"{path}: file is missing") from e
    except yaml.YAMLError as e:
        raise ShardError(f"{path}: not plain YAML ({str(e).splitlines()[0]})") from e
    except UnicodeDecodeError as e:
        raise ShardError(f"{path}: not UTF-8 text") from e
    if not isinstance(data, dict):
        raise ShardError(f"{path}: expected a mapping at the top level")
    return data


def rebuild_command(data: dict, folder: Path) -> str:
    """The command that writes the folder of manifest ``data`` again (with this version's schema)."""
    src = data.get("source") if isinstance(data.get("source"), dict) else {}
    if data.get("kind") == "stage2":
        return (f"python -m recon stage2 --data {src.get('data', 'DATA')} --good {src.get('good_run', 'GOOD_RUN')} "
                f"--bad {src.get('bad_run', 'BAD_RUN')} --out {folder}")
    if data.get("name") == "render":
        return f"python -m datagen render {src.get('spec', 'MESH')} --out {folder} --force"
    return f"python -m datagen build {data.get('name', 'NAME')} --out NEW_FOLDER"


def _check_version(data: dict, path: Path) -> None:
    """Refuse, in one line, a manifest of another schema version: an earlier one names the
    command that rebuilds the folder, a later one the version this package reads."""
    version = data.get("schema_version")
    if not isinstance(version, int) or isinstance(version, bool):
        return  # (the model names the field)
    stage2 = data.get("stage2_schema_version")
    if version < SCHEMA_VERSION or (data.get("kind") == "stage2" and isinstance(stage2, int)
                                    and stage2 < STAGE2_SCHEMA_VERSION):
        raise ShardError(f"{path}: schema_version {version} is no longer read (this version reads "
                         f"{SCHEMA_VERSION}); rebuild the folder: "
                         f"{rebuild_command(data, path.parent)}")
    if version > SCHEMA_VERSION:
        raise ShardError(f"{path}: schema_version {version} is newer than this package reads ({SCHEMA_VERSION}); "
                         "update densepc")


def read_manifest(folder: str | os.PathLike) -> Manifest:
    """The manifest of a dataset or stage-2 folder, validated (ShardError of one line otherwise)."""
    path = Path(folder) / MANIFEST
    data = load_yaml(path)
    _check_version(data, path)
    return make_manifest_model(data, path)


def shard_index(manifest: Manifest) -> list[tuple[str, int]]:
    """``[(file name, rows), ...]`` of the manifest's shards in order."""
    return [(s.file, s.rows) for s in manifest.shards]


def leftovers(folder: str | os.PathLike) -> list[Path]:
    """Temporary files and folders of killed runs in ``folder``: ``*.partial*`` (shards, render
    folders ``<name>.partial-*``) and :data:`common.files.TMP_PREFIX` temporaries."""
    folder = Path(folder)
    found = set(folder.glob("*" + PARTIAL_SUFFIX + "*")) | set(folder.glob(TMP_PREFIX + "*"))
    return sorted(found)


def remove_leftovers(folder: str | os.PathLike) -> list[Path]:
    """Delete :func:`leftovers`: the ``*.partial*`` shards and folders here, the temporaries of
    :func:`common.files.remove_temporaries` (only call this while holding the folder's lock)."""
    import shutil

    gone = []
    for p in sorted(Path(folder).glob("*" + PARTIAL_SUFFIX + "*")):
        log.info("removing leftover %s", p)
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
        gone.append(p)
    for p in remove_temporaries(folder):
        log.info("removed leftover %s", p)
        gone.append(p)
    return gone
