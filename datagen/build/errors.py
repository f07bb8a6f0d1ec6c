"""The error of a build that cannot start or go on."""

from __future__ import annotations

from common.errors import expected


@expected
class BuildError(RuntimeError):
    """A build cannot start or go on (bad catalogue entry, foreign output folder, ...)."""
