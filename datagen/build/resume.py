"""What a rerun of a build into its folder keeps: the previous manifest must be of the same
build, leftovers of killed runs and shards outside the plan are removed, and a finished shard
is kept only when its sha256 equals the one the previous manifest recorded and its stored keys
equal the plan (any other shard is rebuilt and the log says why)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from common.files import LOCK_NAME, TMP_PREFIX
from common.options import declared_option
from .. import shards
from ..settings import BuildOptions
from .errors import BuildError
from .planning import BuildPlan, _resumed
from .workers import printable

log = logging.getLogger(__package__)


def previous_shards(out: Path, plan: BuildPlan) -> dict:
    """The shards the previous manifest in ``out`` recorded (file name -> entry; none without
    a manifest); BuildError when it is of another build, or when ``out`` holds files no build writes."""
    mpath = out / shards.MANIFEST
    if not mpath.exists():
        foreign = _foreign_entries(out)
        if foreign:
            raise BuildError(f"{out}: holds files that are not of a build ({', '.join(foreign[:3])}"
                             f"{', ...' if len(foreign) > 3 else ''}); use an empty or new --out folder")
        return {}
    old = shards.read_manifest(out)
    if old.kind != "model" or old.name != plan.name or old.config.render != plan.render:
        raise BuildError(f"{out} holds another build ({old.get('name')!r} with other settings); "
                         "use another --out or delete it")
    for key, value in _resumed(strict_materials=plan.strict_materials).items():
        default = declared_option(BuildOptions, key)[0].default
        was = old.config.get(key, default)
        if (bool(was) if isinstance(default, bool) else was) != value:
            raise BuildError(f"{out} holds a build with {key}={was}; use another --out or the same setting")
    return {s.file: s.plain() for s in old.shards}


def remove_unplanned(out: Path, n_shards: int) -> None:
    """Remove the leftovers of killed runs and the shards past the plan's ``n_shards``."""
    shards.remove_leftovers(out)
    for extra in out.glob("shard-*.h5"):
        try:
            idx = int(extra.stem.split("-")[1])
        except ValueError:
            continue
        if idx >= n_shards:
            log.warning("removing %s: not part of the plan", extra)
            extra.unlink()


def finished_shards(out: Path, plan: BuildPlan, recorded: dict) -> dict[int, dict]:
    """Shard index -> info of the finished shards of ``plan`` in ``out`` that are kept."""
    done: dict[int, dict] = {}
    for i, (chunk, h) in enumerate(zip(plan.chunks(), plan.hashes())):
        info = _existing_shard(out / shards.shard_name(i), h, [r.key for r in chunk],
                               recorded.get(shards.shard_name(i)))
        if info is not None:
            done[i] = info
    return done


def _existing_shard(path: Path, plan_hash: str, keys: list[str], recorded: dict | None) -> dict | None:
    """Info of a finished shard that may be kept on resume, else None (the shard is removed and
    the log says why). Kept only when its sha256 equals ``recorded`` (the previous manifest's
    entry) and its stored keys equal the plan."""
    if not path.exists():
        return None
    why = None
    if recorded is None or not recorded.get("sha256"):
        why = "it is not recorded in the previous manifest"
    else:
        digest = shards.sha256_file(path)
        if digest != recorded["sha256"]:
            why = f"its sha256 {digest[:12]}... differs from the manifest's {str(recorded['sha256'])[:12]}..."
    if why is None:
        try:
            with shards.open_shard(path) as f:
                planned = json.loads(f.attrs.get("planned_keys", "null"))
                stored = shards.decode_strings(f["key"][()]) if "key" in f else None
                failures = json.loads(f.attrs.get("failures", "[]"))
                degraded = json.loads(f.attrs["degraded"])
                agreement = json.loads(f.attrs["raycast_agreement"])
                rows = int(f.attrs.get("rows", -1))
                if f.attrs.get("plan_hash") != plan_hash:
                    why = "it was built with other settings (plan_hash)"
                elif planned != [printable(k) for k in keys]:
                    why = "its planned keys differ from the plan"
                elif stored is None or stored != [k for k in planned if k not in {x[0] for x in failures}]:
                    why = "its stored keys differ from the plan"
        except (shards.ShardError, ValueError, TypeError, KeyError, OSError) as e:
            why = f"it is unreadable ({' '.join(str(e).split())})"
    if why is not None:
        log.warning("%s: rebuilding it: %s", path.name, why)
        path.unlink()
        return None
    return {"file": path.name, "rows": rows, "sha256": recorded["sha256"], "bytes": path.stat().st_size,
            "failures": [tuple(x) for x in failures], "degraded": [tuple(x) for x in degraded], "resumed": True,
            "agreement": agreement}


def _foreign_entries(out: Path) -> list[str]:
    """Names in ``out`` that no build writes (a folder without a manifest must hold only these)."""
    ours = (shards.MANIFEST, LOCK_NAME)
    return sorted(p.name for p in out.iterdir()
                  if p.name not in ours and not p.name.startswith(TMP_PREFIX) and not p.name.startswith("shard-"))
