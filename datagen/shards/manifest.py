"""The dataset folder: ``manifest.yaml`` (plain YAML, written atomically, read with
``yaml.safe_load`` only) and the leftovers of killed runs."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import yaml

from common.files import TMP_PREFIX, atomic_write, remove_temporaries
from .schema import MANIFEST, PARTIAL_SUFFIX, ShardError
from .writer import _fsync_dir

log = logging.getLogger(__package__)


def write_manifest(folder: str | os.PathLike, data: dict) -> Path:
    """Write ``manifest.yaml`` atomically with ``yaml.safe_dump`` (plain data only)."""
    folder = Path(folder)
    path = atomic_write(folder / MANIFEST, yaml.safe_dump(data, sort_keys=False, allow_unicode=True))
    _fsync_dir(folder)
    return path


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


def read_manifest(folder: str | os.PathLike) -> dict:
    """The manifest of a dataset folder (plain data)."""
    data = load_yaml(Path(folder) / MANIFEST)
    if "shards" not in data:
        raise ShardError(f"{Path(folder) / MANIFEST}: has no 'shards' list")
    return data


def shard_index(manifest: dict) -> list[tuple[str, int]]:
    """``[(file name, rows), ...]`` of the manifest's shards in order."""
    return [(s["file"], int(s["rows"])) for s in manifest["shards"]]
