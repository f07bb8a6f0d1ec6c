"""The package version, declared once: ``[project] version`` of pyproject.toml.

In a source tree the file itself is read (so a changed version needs no reinstall);
an installed copy without the file reads its distribution metadata.
"""

from __future__ import annotations

import functools
import tomllib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

DISTRIBUTION = "densepc"


@functools.cache
def package_version() -> str:
    """The version string, or ``"unknown"`` when neither source is there."""
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    try:
        project = tomllib.loads(pyproject.read_text(encoding="utf-8")).get("project", {})
        if project.get("name") == DISTRIBUTION and isinstance(project.get("version"), str):
            return project["version"]
    except (OSError, tomllib.TOMLDecodeError):
        pass
    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "unknown"
