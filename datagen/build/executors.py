"""How a build's shard tasks run: in this process, on joblib's loky workers, on a local Dask
cluster or on the workers of an external Dask scheduler; the workers are replaced every
``recycle`` shards each. The parent takes each shard's result as it comes and reports the
progress (:class:`common.progress.Progress`: a bar on a terminal, else a line every
:data:`PROGRESS_EVERY` seconds)."""

from __future__ import annotations

import logging

from common.progress import Progress
from .errors import BuildError
from .workers import run_shard

log = logging.getLogger(__package__)

#: seconds between two progress lines of a build whose stderr is not a terminal
PROGRESS_EVERY = 10.0

#: what each worker of an external cluster evaluates before a build: this package's version,
#: or the error of importing it (run through the builtin ``eval``, which every worker can
#: unpickle: a worker that cannot unpickle a task breaks its connection and is restarted, so a
#: build whose tasks no worker can import would wait forever)
_WORKER_PROBE = ("__import__('datagen') and "
                 "__import__('common.version', fromlist=['package_version']).package_version()")


#: seconds a build on an external cluster waits for its first worker
WORKER_WAIT = 30


def check_dask_workers(client) -> None:
    """Raise BuildError when no worker joins ``client``'s cluster within :data:`WORKER_WAIT`
    seconds, or naming the first worker that cannot import this package or runs another
    version of it."""
    from common.version import package_version

    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT)
    except TimeoutError:
        address = getattr(client.scheduler, "address", "the scheduler")
        raise BuildError(f"no Dask worker joined {address} within {WORKER_WAIT} s; start the workers "
                         f"first (dask worker {address})") from None
    ours = package_version()
    for address, got in sorted(client.run(eval, _WORKER_PROBE, on_error="return").items()):
        if isinstance(got, BaseException):
            raise BuildError(f"Dask worker {address} cannot import datagen ({type(got).__name__}: "
                             f"{' '.join(str(got).split())[:200]}); install this package on every worker")
        if got != ours:
            raise BuildError(f"Dask worker {address} runs datagen {got}, this build {ours}; "
                             "install the same version on every worker")


def _restart_dask_workers(client) -> None:
    """Restart the workers of a Dask cluster through their nannies (a worker without a nanny
    cannot be restarted: it is left running and the log says so)."""
    workers = list(client.scheduler_info(n_workers=-1)["workers"])
    try:
        client.restart_workers(workers, raise_for_error=True)
    except Exception as e:  # e.g. workers started with --no-nanny
        log.warning("Dask workers not recycled (%s: %s)", type(e).__name__, " ".join(str(e).split())[:200])
    else:
        log.info("recycled %d Dask workers", len(workers))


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
        if options.backend == "loky":
            _run_loky(todo, options.jobs, options.recycle, consume)
        elif options.backend == "dask" and options.scheduler:
            _run_on_scheduler(todo, options.scheduler, options.recycle, consume)
        elif options.backend == "dask":
            _run_local_dask(todo, options.jobs, options.recycle, consume)
        else:
            raise BuildError(f"unknown backend {options.backend!r} (loky, dask)")
    finally:
        progress.close()


def _run_loky(todo: list, jobs: int, recycle: int, consume) -> None:
    """In this process (one job), else on joblib's loky workers."""
    from joblib import Parallel, delayed, parallel_config

    if jobs <= 1:
        consume(run_shard(t) for t in todo)
        return
    from joblib.externals.loky import get_reusable_executor

    # recycle the worker processes every `recycle` shards each, so that whatever a
    # renderer leaks cannot accumulate over thousands of models
    step = jobs * max(int(recycle), 1)
    for i in range(0, len(todo), step):
        with parallel_config(backend="loky", n_jobs=jobs):
            consume(Parallel(return_as="generator_unordered")(
                delayed(run_shard)(t) for t in todo[i:i + step]))
        if i + step < len(todo):
            get_reusable_executor().shutdown(wait=True, kill_workers=True)


def _dask_batch(client, tasks: list, consume) -> None:
    from dask.distributed import as_completed

    # the tasks go to the cluster's workers as they are (joblib's dask backend runs them
    # in this process when the cluster has a single thread); a lost worker's tasks are
    # rerun by the scheduler on the others
    consume(f.result() for f in as_completed(client.map(run_shard, tasks, pure=False)))


def _run_on_scheduler(todo: list, scheduler: str, recycle: int, consume) -> None:
    """On the workers of an external cluster: between batches of ``recycle`` shards per worker
    its workers are restarted by their nannies (a lost worker's tasks go to the others)."""
    from dask.distributed import Client

    with Client(scheduler) as client:
        check_dask_workers(client)
        i = 0
        while i < len(todo):
            workers = list(client.scheduler_info(n_workers=-1)["workers"])
            step = max(len(workers), 1) * max(int(recycle), 1)
            _dask_batch(client, todo[i:i + step], consume)
            i += step
            if i < len(todo):
                _restart_dask_workers(client)


def _run_local_dask(todo: list, jobs: int, recycle: int, consume) -> None:
    """On a fresh local cluster every ``recycle`` shards per worker, as the loky workers are
    replaced, so that whatever a renderer leaks cannot accumulate."""
    from dask.distributed import Client, LocalCluster

    step = max(jobs, 1) * max(int(recycle), 1)
    for i in range(0, len(todo), step):
        with LocalCluster(n_workers=max(jobs, 1), threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            _dask_batch(client, todo[i:i + step], consume)
