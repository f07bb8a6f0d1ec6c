"""What a source lists: :class:`ModelRef` (one model, or one Pix3D image, a dataset is built
from), :data:`SPLITS` and :class:`SourceError`, the error of every source listing."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from common.errors import expected

logger = logging.getLogger(__package__)

#: Valid split names.
SPLITS = ("train", "val", "test")


@expected
class SourceError(ValueError):
    """A source listing (ShapeNet, folder, Pix3D, split file, denylist) or its settings are unusable."""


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


def _skip(skipped: list | None, path: str | os.PathLike, reason: str) -> None:
    logger.warning("skipping %s: %s", path, reason)
    if skipped is not None:
        skipped.append((str(path), reason))
