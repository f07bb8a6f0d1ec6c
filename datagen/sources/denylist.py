"""Keys of models to skip: :data:`BUILTIN_DENYLIST` (models known to be broken) plus any set
or text file given (one key per line, ``#`` starts a comment)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from .refs import SourceError

#: Keys of models known to be unusable (broken meshes or textures). Merged with
#: any denylist given to the listing functions.
BUILTIN_DENYLIST: frozenset[str] = frozenset()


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
