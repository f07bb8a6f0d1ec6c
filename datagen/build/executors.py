"""How a build's shard tasks run: in this process, on joblib's loky workers, on a local Dask
cluster or on the workers of an external Dask scheduler (:func:`common.workers.run_tasks`); the
workers are replaced every ``recycle`` shards each. The parent takes each shard's result as it
comes and reports the progress (:class:`common.progress.Progress`: a bar on a terminal, else a
line every :data:`PROGRESS_EVERY` seconds)."""

from __future__ import annotations

from common import workers
from common.progress import Progress
from .errors import BuildError
from .workers import run_shard

#: seconds between two progress lines of a build whose stderr is not a terminal
PROGRESS_EVERY = 10.0


def check_dask_workers(client) -> None:
    """Raise BuildError when no worker of ``client``'s cluster joins in time, or naming the first
    worker that cannot import datagen or runs another version of it
    (:func:`common.workers.check_dask_workers`)."""
    workers.check_dask_workers(client, "datagen", BuildError)


def run_tasks(todo: list, options, done: dict, write, already: int, total: int) -> None:
    """Run the shard tasks ``todo`` on the workers ``options`` (:class:`datagen.settings.BuildOptions`)
    say; each shard's info goes into ``done`` under its index as it comes, then ``write(False)``
    rewrites the manifest. ``already`` of the ``total`` models were done before."""
    progress = Progress("build", total, "model", enabled=not options.quiet, every=PROGRESS_EVERY, done=already)

    def consume(results):
        for info in results:
            done[info["index"]] = info
            progress.update(info["models"])
            if info["failures"]:
                progress.write(f"{info['file']}: {len(info['failures'])} model(s) failed: "
                               + "; ".join(f"{k}: {r}" for k, r in info["failures"][:3]))
            write(False)

    try:
        # the workers are recycled every `recycle` shards each, so that whatever a renderer
        # leaks cannot accumulate over thousands of models
        workers.run_tasks(run_shard, todo, consume, backend=options.backend, jobs=options.jobs,
                          scheduler=options.scheduler, recycle=options.recycle, package="datagen", error=BuildError)
    finally:
        progress.close()
