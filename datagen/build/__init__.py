"""Dataset builds: plan, render in parallel (joblib loky or Dask), resume, record failures.

The plan is a pure function of the catalogue entry and the source listing: the
models sorted by key, cut into shards of ``shard_size``. Every model's seed
comes from the build seed and its key (:func:`datagen.render.model_seed`), so
the arrays do not depend on ``--jobs``, the backend or the order of work.

Workers get plain data (the models of one shard and the settings), render, and
write their shard under a unique temporary name that is published once
complete, and only if no file has its name yet (a Dask task that runs twice
finds its twin's identical file and keeps it); they never write the manifest.
The parent collects results under :class:`common.progress.Progress` (a bar on a terminal,
else a log line every few seconds) and rewrites ``manifest.yaml`` after every shard.

A build holds an exclusive lock on its output folder (:func:`common.files.folder_lock`):
a second build into the same folder is refused with one line naming the
holder. Rerunning a build removes the leftovers of killed runs
(:func:`datagen.shards.remove_leftovers`) and keeps a finished shard only when
its sha256 equals the one the previous manifest recorded and its stored keys
equal the plan (``plan_hash``, ``planned_keys`` and the ``key`` dataset); any
other shard is rebuilt and the log says why. So an interrupted build ends with
exactly the dataset an uninterrupted one gives.

Modules, in the order a build goes through them: ``builder`` (:func:`build`,
:func:`check_build_args`), ``planning`` (:func:`plan`, :class:`BuildPlan`, the plan hash,
:func:`parse_model_spec`), ``resume`` (what a rerun keeps), ``executors`` (loky, local
Dask or a scheduler's workers, the progress), ``workers`` (:func:`run_shard` and the
rendering of one shard's models), ``manifest`` (``manifest.yaml``), ``errors`` (:class:`BuildError`).
"""


from __future__ import annotations

from .builder import build, check_build_args
from .errors import BuildError
from .planning import BuildPlan, parse_model_spec, plan
from .workers import (THREADS_ENV, add_mesh_columns, available_cores, empty_shapes, mesh_for_ref, render_rows,
                      set_worker_threads, shard_attrs, worker_threads)

__all__ = ["THREADS_ENV", "BuildError", "BuildPlan", "add_mesh_columns", "available_cores", "build",
           "check_build_args", "empty_shapes", "mesh_for_ref", "parse_model_spec", "plan", "render_rows",
           "set_worker_threads", "shard_attrs", "worker_threads"]
