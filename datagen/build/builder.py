"""A build from start to end: arguments checked, the plan made, the output folder locked,
the finished shards of an earlier run kept, the others rendered, the manifest rewritten after
every shard."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from common import limits
from common.errors import InputError
from common.files import folder_lock
from common.options import check_values
from .. import shards
from ..settings import BuildOptions
from .executors import run_tasks
from .manifest import make_manifest
from .planning import BuildPlan, make_plan
from .resume import finished_shards, previous_shards, remove_unplanned
from .workers import ShardTask, worker_threads

log = logging.getLogger(__package__)


def build(name: str, out, options: BuildOptions | None = None) -> dict:
    """Build (or resume) catalogue dataset ``name`` into folder ``out``; returns the manifest.

    ``options``: those of ``python -m datagen build`` (:class:`datagen.settings.BuildOptions`;
    default: their defaults). ``options.entry`` is the catalogue entry itself instead of
    ``name``'s in ``options.catalogue``.

    ``options.recycle``: worker processes are replaced after rendering this many shards each, so
    that memory stays flat over long builds: loky workers (several jobs), a local Dask cluster,
    and the workers of an external ``scheduler`` (restarted through their nannies; workers
    started without a nanny are left running, with a warning).
    ``options.strict_materials``: models with a missing MTL or texture fail instead of being
    rendered degraded; False takes the entry's ``strict_materials`` (default false).
    """
    from ..sources import catalogue_entry

    options = BuildOptions() if options is None else options
    check_build_args(out, options)
    entry = options.entry if options.entry is not None else catalogue_entry(name, options.catalogue)
    out = Path(out)
    plan = make_plan(name, entry, options)
    with folder_lock(out, f"build {name}"):
        return _build_locked(out, plan, options)


def check_build_args(out, options: BuildOptions) -> None:
    """Refuse bad build arguments before any work (InputError naming the option; the values
    by their declaration in :class:`datagen.settings.BuildOptions`)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "--out names a file, not a folder")
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise InputError(out, "output folder is not writable")
    check_values(BuildOptions, jobs=options.jobs, limit=options.limit, recycle=options.recycle,
                 backend=options.backend)


def _build_locked(out: Path, plan: BuildPlan, options: BuildOptions) -> dict:
    from ..mitsuba import select_variant, variant_info

    chunks, hashes = plan.chunks(), plan.hashes()
    recorded = previous_shards(out, plan)
    remove_unplanned(out, len(chunks))

    variant = select_variant()
    vinfo = variant_info()
    log.info("Mitsuba variant: %s", variant)
    # (workers on other hosts see the caps of this one)
    env = {k: os.environ[k] for k in ("DRJIT_LIBLLVM_PATH", *(c.env for c in limits.CAPS.values()))
           if k in os.environ}
    threads = worker_threads(options.jobs, options.scheduler)

    done = finished_shards(out, plan, recorded)
    todo = [ShardTask(i, chunks[i], plan.render, plan.seed, hashes[i], str(out), variant, env, plan.strict_materials,
                      plan.photo, threads) for i in range(len(chunks)) if i not in done]
    write = lambda complete: shards.write_manifest(out, make_manifest(plan, done, vinfo, complete))  # noqa: E731
    write(not todo)
    if todo:
        log.info("%s: %d models in %d shards, %d to render (%d done)", plan.name, len(plan.refs), len(chunks),
                 sum(len(t.refs) for t in todo), len(done))
        run_tasks(todo, options, done, write, already=sum(len(chunks[i]) for i in done), total=len(plan.refs))
        write(True)
    return shards.read_manifest(out)
