"""The one error of every bad mesh input (:class:`MeshError`) and the helpers that word it."""

from __future__ import annotations

import os

from common.errors import InputError, expected


def display_path(path) -> str:
    """A printable form of ``path`` (str, bytes or PathLike), even for non-UTF-8 names.

    Undecodable bytes appear as ``\\xNN`` escapes.
    """
    try:
        s = os.fsdecode(os.fspath(path))
    except TypeError:
        s = str(path)
    return s.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


@expected
class MeshError(ValueError):
    """A mesh file (or in-memory mesh) that cannot be used.

    Attributes:
        path: the file, as a str (``os.fsdecode`` of the given path; may hold
            surrogate escapes for non-UTF-8 names, so it can be opened again).
        problem: one-line description of what is wrong.

    ``str(e)`` is ``"<printable path>: <problem>"``.
    """

    def __init__(self, path, problem: str):
        try:
            self.path = os.fsdecode(os.fspath(path))
        except TypeError:
            self.path = str(path)
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{display_path(self.path)}: {self.problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem))


def _capped(mesh_path, check, *args, what: str | None = None):
    """``check(*args)`` of :mod:`common.limits`; its refusal becomes a MeshError naming the mesh."""
    try:
        return check(*args)
    except InputError as e:
        raise MeshError(mesh_path, f"{what}: {e.problem}" if what else e.problem) from None


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if len(text) > 200:
        text = text[:197] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
