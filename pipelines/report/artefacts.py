"""Readers of a pipeline folder's artefacts: JSON and YAML files, the dataset, loss.csv, the evaluations."""

from __future__ import annotations

import csv
import json
from pathlib import Path

#: run folders, in the order they are shown (others found under runs/ follow)
RUN_NAMES = ("coord_good", "coord_bad", "mdcn", "mtdcn")
#: dataset, evaluation and oracle folders, the first of each pair seen-and-unseen, the second unseen only
DATA_DIRS = ("data", "data-unseen")
EVAL_DIRS = ("eval", "eval-unseen")
ORACLE_DIRS = ("oracle", "oracle-unseen")


def read_json(path: Path):
    """(object, None) of a JSON file, or (None, reason)."""
    if not path.is_file():
        return None, f"{path.name} not found in {path.parent}"
    try:
        return json.loads(path.read_text()), None
    except (OSError, ValueError) as e:
        return None, f"{path} is unreadable: {e}"


def read_folder_manifest(folder: Path):
    """(the manifest of a dataset or stage-2 folder, None) or (None, why it is unavailable)."""
    from datagen import shards

    if not (folder / shards.MANIFEST).is_file():
        return None, f"{shards.MANIFEST} not found in {folder}"
    try:
        return shards.read_manifest(folder), None
    except shards.ShardError as e:  # a broken manifest is reported, not raised
        return None, str(e)


def dataset_summary(folder) -> dict:
    """What a person needs to know about a built dataset folder (manifest + shards).

    Returns a dict: ``name``, ``description``, ``complete``, ``resolution``, ``views``,
    ``spp``, ``points``, ``U`` (None where not recorded), ``counts`` ({category: {split:
    n}} counted from the shards' ``category`` / ``split`` columns), ``group``
    ({category: "seen" | "unseen" | ""}), ``n_models``, ``bytes`` (shard files),
    ``failures`` (number of failed models) and ``keys`` ({category: [keys]}).
    """
    from datagen import shards

    folder = Path(folder)
    m = shards.read_manifest(folder)
    render = (m.get("config") or {}).get("render") or {}
    info = {"name": m.get("name"), "description": (m.get("description") or "").strip(),
            "complete": m.get("complete", True), "resolution": render.get("resolution"),
            "views": render.get("views"), "spp": render.get("spp"), "points": render.get("points"),
            "U": (render.get("gt") or {}).get("U", render.get("U")), "counts": {}, "keys": {},
            "failures": len(m.get("failures") or []), "bytes": 0}
    for s in m.get("shards") or []:
        path = folder / s["file"]
        if not path.is_file():
            continue
        info["bytes"] += path.stat().st_size
        with shards.open_shard(path) as f:
            cats = shards.decode_strings(f["category"][:])
            splits = shards.decode_strings(f["split"][:])
            keys = shards.decode_strings(f["key"][:])
            if info["resolution"] is None and "resolution" in f.attrs:
                info["resolution"] = int(f.attrs["resolution"])
            if info["views"] is None and "rgb" in f:
                info["views"] = int(f["rgb"].shape[1])
            if info["points"] is None and "points" in f:
                info["points"] = int(f["points"].shape[1])
            if info["U"] is None and "U" in f.attrs:
                info["U"] = int(f.attrs["U"])
        for c, sp, k in zip(cats, splits, keys):
            d = info["counts"].setdefault(c, {})
            d[sp] = d.get(sp, 0) + 1
            info["keys"].setdefault(c, []).append(k)
    cats = m.get("categories") or {}
    seen = set(cats.get("seen") or []) if isinstance(cats, dict) else set(cats)
    unseen = set(cats.get("unseen") or []) if isinstance(cats, dict) else set()
    info["group"] = {c: "seen" if c in seen else "unseen" if c in unseen else "" for c in info["counts"]}
    info["n_models"] = sum(sum(d.values()) for d in info["counts"].values())
    return info


def read_loss_csv(path) -> dict:
    """Rows of a run's loss.csv by scope: ``{"epoch": [...], "step": [...]}``, numbers as floats (None if empty)."""
    out: dict[str, list[dict]] = {"epoch": [], "step": []}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            rec = {}
            for k, v in row.items():
                if k == "scope":
                    rec[k] = v
                    continue
                try:
                    rec[k] = float(v) if v not in ("", None) else None
                except ValueError:
                    rec[k] = None
            out.setdefault(rec.get("scope") or "epoch", []).append(rec)
    return out


def load_evaluations(out: Path, dirs=EVAL_DIRS) -> tuple[dict, list[str], list[Path]]:
    """Groups of the metrics.json files under ``out/<dir>`` merged: (groups, methods, files read).

    ``groups`` is ``{group: {"categories": {cat: {method: figures}}, "mean": {method: figures}}}``
    as recon.evaluation writes it; a group found in two files is taken from the first.
    """
    groups: dict = {}
    methods: list[str] = []
    files = []
    for d in dirs:
        js, _ = read_json(Path(out) / d / "metrics.json")
        if not isinstance(js, dict):
            continue
        files.append(Path(out) / d / "metrics.json")
        for m in js.get("methods") or []:
            if m not in methods:
                methods.append(m)
        for g, grp in (js.get("groups") or {}).items():
            if g not in groups and isinstance(grp, dict):
                groups[g] = grp
    return groups, methods, files


def records_by_key(out: Path, dirs=EVAL_DIRS) -> dict:
    """{(key, method): row} of the metrics.csv files (per-model figures)."""
    rec = {}
    for d in dirs:
        p = Path(out) / d / "metrics.csv"
        if not p.is_file():
            continue
        with open(p, newline="") as f:
            for row in csv.DictReader(f):
                rec.setdefault((row.get("key"), row.get("method")), row)
    return rec
