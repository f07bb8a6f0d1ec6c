"""``python -m datagen verify DIR``: everything a reader could trip over, named by shard and row."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from . import shards

log = logging.getLogger(__name__)


def _check_row(f, name: str, r: int, problems: list, path: Path):
    try:
        return f[name][r]
    except Exception as e:  # corrupt chunk: checksum filter or decompression failure
        problems.append(f"{path.name}: row {r}: dataset {name!r} is unreadable ({type(e).__name__}: {e})")
        return None


def verify_shard(path: Path, expected: dict | None, checksums: bool = True) -> list[str]:
    """Problems found in one shard (empty list when it is sound)."""
    problems: list[str] = []
    if not path.exists():
        return [f"{path.name}: shard file is missing"]
    if expected is not None:
        size = path.stat().st_size
        if "bytes" in expected and size != expected["bytes"]:
            problems.append(f"{path.name}: size {size} bytes, manifest says {expected['bytes']} (truncated or altered)")
        if checksums and "sha256" in expected:
            digest = shards.sha256_file(path)
            if digest != expected["sha256"]:
                problems.append(f"{path.name}: sha256 {digest[:12]}... does not match the manifest "
                                f"({expected['sha256'][:12]}...)")
    try:
        f = shards.open_shard(path)
    except shards.ShardError as e:
        return problems + [str(e).replace(str(path), path.name)]
    with f:
        n = int(f.attrs.get("rows", -1))
        if expected is not None and n != int(expected.get("rows", n)):
            problems.append(f"{path.name}: {n} rows, manifest says {expected['rows']}")
        if int(f.attrs.get("schema_version", -1)) != shards.SCHEMA_VERSION:
            problems.append(f"{path.name}: schema_version {f.attrs.get('schema_version')} != {shards.SCHEMA_VERSION}")
        for a in ("K", "view_extrinsic", "resolution"):
            if a not in f.attrs:
                problems.append(f"{path.name}: attribute {a!r} is missing")
        for name, (kind, ndim) in shards.REQUIRED.items():
            if name not in f:
                problems.append(f"{path.name}: dataset {name!r} is missing")
                continue
            ds = f[name]
            if ds.shape[0] != n:
                problems.append(f"{path.name}: dataset {name!r} has {ds.shape[0]} rows, expected {n}")
            if kind == "str":
                if ds.dtype.kind != "O":
                    problems.append(f"{path.name}: dataset {name!r} should hold strings, has {ds.dtype}")
            elif ds.dtype != np.dtype(kind):
                problems.append(f"{path.name}: dataset {name!r} has dtype {ds.dtype}, expected {kind}")
            if ds.ndim != ndim:
                problems.append(f"{path.name}: dataset {name!r} has {ds.ndim} dimensions, expected {ndim}")
        if problems:
            return problems
        for r in range(n):
            arrs = {name: _check_row(f, name, r, problems, path) for name in shards.REQUIRED}
            if any(v is None for v in arrs.values()):
                continue
            split = arrs["split"].decode() if isinstance(arrs["split"], bytes) else arrs["split"]
            if split not in ("train", "val", "test"):
                problems.append(f"{path.name}: row {r}: split {split!r} is not train/val/test")
            for name in ("in_extrinsic", "coord", "view_depth", "points"):
                if not np.isfinite(arrs[name].astype(np.float32)).all():
                    problems.append(f"{path.name}: row {r}: {name} has non-finite values")
            vd = arrs["view_depth"]
            if (vd < 0).any():
                problems.append(f"{path.name}: row {r}: view_depth has negative values")
            empty_tex = (vd == 0)[..., None] & (arrs["view_texture"] != 0)
            if empty_tex.any():
                problems.append(f"{path.name}: row {r}: view_texture is set where view_depth is empty")
            cm = arrs["coord_mask"]
            if (np.abs(arrs["coord"][~cm]) > 0).any():
                problems.append(f"{path.name}: row {r}: coord is non-zero outside coord_mask")
            if cm.any() and (np.abs(arrs["coord"][cm].astype(np.float32)) > 1.0).any():
                problems.append(f"{path.name}: row {r}: coord outside the unit box of the object frame")
            if not arrs["mask"].any(axis=(1, 2)).all():
                problems.append(f"{path.name}: row {r}: an input view has an empty silhouette")
            if not (vd > 0).any(axis=(1, 2)).all():
                problems.append(f"{path.name}: row {r}: a fixed view has an empty depth map")
            rgbv = arrs["points"][:, 3:]
            if (rgbv < 0).any() or (rgbv > 1).any():
                problems.append(f"{path.name}: row {r}: point colours outside [0, 1]")
    return problems


def verify(folder, checksums: bool = True) -> list[str]:
    """All problems of a dataset folder: manifest, every shard, every row. Empty when sound."""
    folder = Path(folder)
    try:
        manifest = shards.read_manifest(folder)
    except shards.ShardError as e:
        return [str(e)]
    problems = []
    if not manifest.get("complete", False):
        problems.append(f"{folder / shards.MANIFEST}: the build is not complete (rerun the build to resume)")
    listed = set()
    keys_seen: dict[str, str] = {}
    for s in manifest.get("shards", []):
        path = folder / s["file"]
        listed.add(s["file"])
        problems += verify_shard(path, s, checksums)
        if path.exists():
            try:
                with shards.open_shard(path) as f:
                    for k in shards.decode_strings(f["key"][:]):
                        if k in keys_seen:
                            problems.append(f"{path.name}: key {k!r} also in {keys_seen[k]}")
                        keys_seen[k] = path.name
            except Exception:
                pass
    for extra in sorted(folder.glob("shard-*.h5")):
        if extra.name not in listed:
            problems.append(f"{extra.name}: not listed in the manifest")
    for partial in sorted(folder.glob("*" + shards.PARTIAL_SUFFIX)):
        problems.append(f"{partial.name}: leftover partial file")
    return problems
