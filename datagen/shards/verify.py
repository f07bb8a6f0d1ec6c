"""``python -m datagen verify DIR``: everything a reader could trip over, named by shard and row.

Two kinds of folder: model builds (``build``, ``render``; the shard schema of
docs/DESIGN.md "Shards") and stage-2 folders (``recon stage2``: manifest
``kind: stage2``, the datasets of :data:`datagen.shards.STAGE2_REQUIRED`). For
both it checks:

* the manifest: readable plain YAML of this schema version, valid
  (:func:`datagen.shards.read_manifest`), complete, every ``file`` entry a plain file
  name inside the folder (an entry naming another place is reported, never
  opened), the planned shards all listed (``shards_planned``; a stage-2 folder's
  shards numbered 0..n-1) and the row counts (per shard against the file, and
  in total against ``counts`` / stage-2 ``rows`` per split);
* every shard: whole-file sha256 and size against the manifest (the sha256 is
  what ``--no-checksums`` skips), the per-dataset and per-attribute checksums
  stored in the shard (:func:`datagen.shards.checksum_problems`; a shard without
  them is a problem), schema, dtypes, shapes, and every row's values;
* the folder: no shard file the manifest does not list, no leftovers of killed
  runs.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from .. import shards
from common.errors import InputError

log = logging.getLogger(__package__)

_SHARD_NAME = re.compile(r"shard-\d{5}\.h5")
_SPLITS = ("train", "val", "test")


def _check_row(f, name: str, r: int, problems: list, path: Path):
    try:
        return f[name][r]
    except Exception as e:  # corrupt chunk: checksum filter or decompression failure
        problems.append(f"{path.name}: row {r}: dataset {name!r} is unreadable ({type(e).__name__}: {e})")
        return None


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def _model_row_problems(a: dict, r: int, name: str) -> list[str]:
    out = []
    for col in ("in_extrinsic", "coord", "view_depth", "points"):
        if not np.isfinite(a[col].astype(np.float32)).all():
            out.append(f"{name}: row {r}: {col} has non-finite values")
    vd = a["view_depth"]
    if (vd < 0).any():
        out.append(f"{name}: row {r}: view_depth has negative values")
    if ((vd == 0)[..., None] & (a["view_texture"] != 0)).any():
        out.append(f"{name}: row {r}: view_texture is set where view_depth is empty")
    cm = a["coord_mask"]
    if (np.abs(a["coord"][~cm]) > 0).any():
        out.append(f"{name}: row {r}: coord is non-zero outside coord_mask")
    if cm.any() and (np.abs(a["coord"][cm].astype(np.float32)) > 1.0).any():
        out.append(f"{name}: row {r}: coord outside the unit box of the object frame")
    if not a["mask"].any(axis=(1, 2)).all():
        out.append(f"{name}: row {r}: an input view has an empty silhouette")
    if not (vd > 0).any(axis=(1, 2)).all():
        out.append(f"{name}: row {r}: a fixed view has an empty depth map")
    rgbv = a["points"][:, 3:]
    if (rgbv < 0).any() or (rgbv > 1).any():
        out.append(f"{name}: row {r}: point colours outside [0, 1]")
    return out


def _stage2_row_problems(a: dict, r: int, name: str) -> list[str]:
    out = []
    for col in ("part_depth", "view_depth"):
        d = a[col]
        if not np.isfinite(d).all():
            out.append(f"{name}: row {r}: {col} has non-finite values")
        elif (d < 0).any():
            out.append(f"{name}: row {r}: {col} has negative values")
    if int(a["source_row"]) < 0:
        out.append(f"{name}: row {r}: source_row is negative")
    return out


#: kind -> (required datasets, required attributes, row check)
_KINDS = {
    "model": (shards.REQUIRED, ("K", "view_extrinsic", "resolution"), _model_row_problems),
    "stage2": (shards.STAGE2_REQUIRED, ("K", "view_extrinsic"), _stage2_row_problems),
}


def folder_kind(manifest: shards.Manifest) -> str:
    """``"stage2"`` for a stage-2 folder's manifest, else ``"model"``."""
    return manifest.kind


def verify_shard(path: Path, expected: dict | None, checksums: bool = True, kind: str = "model") -> list[str]:
    """Problems found in one shard (empty list when it is sound)."""
    required, required_attrs, row_check = _KINDS[kind]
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
                                f"({str(expected['sha256'])[:12]}...)")
    try:
        f = shards.open_shard(path)
    except shards.ShardError as e:
        return problems + [str(e).replace(str(path), path.name)]
    with f:
        soft: list = []  # unreadable datasets: the row checks below name the rows
        problems += shards.checksum_problems(f, path, soft=soft)
        problems += [p for p in soft if "not covered" in p or not any(f"dataset {d!r}" in p for d in required)]
        schema: list[str] = []
        n = int(f.attrs.get("rows", -1))
        if expected is not None and n != int(expected.get("rows", n)):
            schema.append(f"{path.name}: {n} rows, manifest says {expected['rows']}")
        if int(f.attrs.get("schema_version", -1)) != shards.SCHEMA_VERSION:
            schema.append(f"{path.name}: schema_version {f.attrs.get('schema_version')} != {shards.SCHEMA_VERSION}")
        for a in required_attrs:
            if a not in f.attrs:
                schema.append(f"{path.name}: attribute {a!r} is missing")
        for name, (dkind, ndim) in required.items():
            if name not in f:
                schema.append(f"{path.name}: dataset {name!r} is missing")
                continue
            ds = f[name]
            if ds.ndim == 0 or ds.shape[0] != n:
                schema.append(f"{path.name}: dataset {name!r} has shape {ds.shape}, expected {n} rows")
            if dkind == "str":
                if ds.dtype.kind != "O":
                    schema.append(f"{path.name}: dataset {name!r} should hold strings, has {ds.dtype}")
            elif ds.dtype != np.dtype(dkind):
                schema.append(f"{path.name}: dataset {name!r} has dtype {ds.dtype}, expected {dkind}")
            if ds.ndim != ndim:
                schema.append(f"{path.name}: dataset {name!r} has {ds.ndim} dimensions, expected {ndim}")
        if schema:
            return problems + schema
        for r in range(n):
            arrs = {name: _check_row(f, name, r, problems, path) for name in required}
            if any(v is None for v in arrs.values()):
                continue
            split = _text(arrs["split"])
            if split not in _SPLITS:
                problems.append(f"{path.name}: row {r}: split {split!r} is not train/val/test")
            problems += row_check(arrs, r, path.name)
    return problems


def _entry_problem(folder: Path, s) -> str | None:
    """Why a manifest shard entry cannot be opened (not a mapping, or its file leaves the folder)."""
    if not isinstance(s, dict) or not isinstance(s.get("file"), str):
        return f"{folder / shards.MANIFEST}: shard entry {s!r} has no file name"
    name = s["file"]
    if Path(name).name != name or name in (".", "..") or "\\" in name or not _SHARD_NAME.fullmatch(name):
        return f"{folder / shards.MANIFEST}: shard entry {name!r} is not a shard file name in the folder; not opened"
    path = folder / name
    if path.is_symlink() and path.resolve().parent != folder.resolve():
        return f"{name}: is a link to {path.resolve()}, outside the folder; not opened"
    return None


def verify(folder, checksums: bool = True) -> list[str]:
    """All problems of a dataset or stage-2 folder (module docstring); empty when sound.

    ``checksums=False`` skips the whole-file sha256 only.

    Raises:
        InputError: ``folder`` is missing or not a folder.
    """
    folder = Path(folder)
    if not folder.exists():
        raise InputError(folder, "no such folder")
    if not folder.is_dir():
        raise InputError(folder, "not a folder (verify takes a dataset folder holding manifest.yaml)")
    try:
        manifest = shards.read_manifest(folder)
    except shards.ShardError as e:
        return [str(e)]
    kind = folder_kind(manifest)
    mname = folder / shards.MANIFEST
    problems = []
    if kind == "model" and not manifest.complete:
        problems.append(f"{mname}: the build is not complete (rerun the build to resume)")
    entries = [s.plain() for s in manifest.shards]
    usable = []
    for s in entries:
        why = _entry_problem(folder, s)
        if why:
            problems.append(why)
        else:
            usable.append(s)
    listed = {s["file"] for s in usable}
    problems += _plan_problems(manifest, kind, mname, len(entries), [s["file"] for s in usable])
    problems += _count_problems(manifest, kind, mname, usable)
    found, split_counts = _shard_problems(folder, usable, checksums, kind)
    problems += found
    if kind == "stage2" and "rows" in manifest:
        got = {k: v for k, v in split_counts.items() if v}
        want = {k: v for k, v in manifest.rows.items() if v}
        if got != want and not problems:
                problems.append(f"{mname}: rows per split {want} do not match the shards ({got})")
    for extra in sorted(folder.glob("shard-*.h5")):
        if extra.name not in listed:
            problems.append(f"{extra.name}: not listed in the manifest")
    for left in shards.leftovers(folder):
        problems.append(f"{left.name}: leftover temporary file of an interrupted run")
    return problems


def _plan_problems(manifest: shards.Manifest, kind: str, mname: Path, n_entries: int, names: list[str]) -> list[str]:
    """The planned shards (shard-00000 .. shard-(n-1), each once) against the listed ``names``."""
    problems = []
    planned = manifest.shards_planned if kind == "model" and manifest.shards_planned is not None else n_entries
    listed = set(names)
    for i in range(planned):
        if shards.shard_name(i) not in listed:
            problems.append(f"{shards.shard_name(i)}: planned but not listed in the manifest (deleted?)")
    for nm in sorted(listed):
        if names.count(nm) > 1:
            problems.append(f"{nm}: listed {names.count(nm)} times in the manifest")
        elif not (_SHARD_NAME.fullmatch(nm) and int(nm[6:11]) < planned):
            problems.append(f"{nm}: listed in the manifest but not part of the plan ({planned} shards)")
    return problems


def _count_problems(manifest: shards.Manifest, kind: str, mname: Path, usable: list) -> list[str]:
    """The row counts of the shard entries against the manifest's totals."""
    listed_rows = sum(s["rows"] for s in usable)
    counts = manifest.counts if kind == "model" else None
    if counts:
        total = sum(v for c in counts.values() for v in c.values())
        if total != listed_rows:
            return [f"{mname}: counts add up to {total} models, the shards hold {listed_rows}"]
    return []


def _shard_problems(folder: Path, usable: list, checksums: bool, kind: str):
    """(problems of each listed shard and keys found in two places, rows per split)."""
    problems: list[str] = []
    split_counts: dict[str, int] = {}
    keys_seen: dict = {}
    for s in usable:
        path = folder / s["file"]
        problems += verify_shard(path, s, checksums, kind)
        if not path.exists():
            continue
        try:
            with shards.open_shard(path) as f:
                ks = shards.decode_strings(f["key"][:])
                # a stage-2 train model has one row per input view: (key, view) is unique there
                ids = list(zip(ks, f["view"][:].tolist())) if kind == "stage2" else ks
                for sp in shards.decode_strings(f["split"][:]):
                    split_counts[sp] = split_counts.get(sp, 0) + 1
        except Exception:  # already reported by verify_shard
            continue
        for k in ids:
            if k in keys_seen:
                problems.append(f"{path.name}: key {k!r} also in {keys_seen[k]}")
            keys_seen[k] = path.name
    return problems, split_counts
