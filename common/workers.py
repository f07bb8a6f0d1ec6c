"""Where a command's independent tasks run: in this process, on joblib's loky workers, on a local
Dask cluster or on the workers of an external Dask scheduler (:func:`run_tasks`); the options
that choose it, declared once for every command that spreads work (:func:`jobs_option`,
:func:`backend_option`, :func:`scheduler_option`); and the check that an external cluster's
workers run this package (:func:`check_dask_workers`).

The builds (:mod:`datagen.build.executors`) and the evaluations
(:mod:`recon.evaluation.scoring`) run their tasks here. A task is a picklable object, the task
function a module-level function that every worker can import; a worker lost in the middle of
a task has its tasks rerun by the scheduler on the others, so a task must be safe to run twice.
"""

from __future__ import annotations

import logging
from typing import Callable, Iterable

from common.options import option

log = logging.getLogger(__name__)

#: the backends :func:`run_tasks` knows
BACKENDS = ("loky", "dask")

#: seconds a command on an external cluster waits for its first worker
WORKER_WAIT = 30


def jobs_option(default: int = 1, help: str = "worker processes"):
    """The ``--jobs`` field of a command's options (``help``: what the workers do there)."""
    return option(default, range=(1, 1024), unit="processes", help=help)


def backend_option(help: str = "how the workers run: joblib's loky or Dask"):
    """The ``--backend`` field of a command's options."""
    return option("loky", choices=BACKENDS, help=help)


def scheduler_option(help: str = "address of a dask.distributed scheduler (tcp://host:8786)"):
    """The ``--scheduler`` field of a command's options."""
    return option(None, default_text="none: a local cluster", help=help)


_LIBC = None


def trim_heap() -> None:
    """Hand freed heap pages back to the OS (glibc ``malloc_trim``; a no-op elsewhere).

    A worker runs task after task, each allocating and freeing arrays of tens of MB; glibc
    raises its mmap threshold after such frees and then serves them from the heap, where freed
    pages stay resident. Trimming after each model keeps a long-running worker's RSS at its
    working-set size (and under loky's leak guard, which restarts a worker whose RSS grew by
    300 MB since its first task).
    """
    global _LIBC
    if _LIBC is None:
        try:
            import ctypes

            lib = ctypes.CDLL("libc.so.6")
            lib.malloc_trim.argtypes = [ctypes.c_size_t]
            _LIBC = lib
        except (OSError, AttributeError):
            _LIBC = False
    if _LIBC:
        _LIBC.malloc_trim(0)


def _probe(package: str) -> str:
    """What each worker of an external cluster evaluates first: ``package``'s version, or the error
    of importing it (a string run through the builtin ``eval``, which every worker can unpickle: a
    worker that cannot unpickle a task breaks its connection and is restarted, so a command whose
    tasks no worker can import would wait forever)."""
    return (f"__import__({package!r}) and "
            "__import__('common.version', fromlist=['package_version']).package_version()")


def check_dask_workers(client, package: str, error: Callable[[str], Exception]) -> None:
    """Raise ``error(message)`` when no worker joins ``client``'s cluster within
    :data:`WORKER_WAIT` seconds, or naming the first worker that cannot import ``package`` or
    runs another version of this package."""
    from common.version import package_version

    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT)
    except TimeoutError:
        address = getattr(client.scheduler, "address", "the scheduler")
        raise error(f"no Dask worker joined {address} within {WORKER_WAIT} s; start the workers "
                    f"first (dask worker {address})") from None
    ours = package_version()
    for address, got in sorted(client.run(eval, _probe(package), on_error="return").items()):
        if isinstance(got, BaseException):
            raise error(f"Dask worker {address} cannot import {package} ({type(got).__name__}: "
                        f"{' '.join(str(got).split())[:200]}); install this package on every worker")
        if got != ours:
            raise error(f"Dask worker {address} runs {package} {got}, this command {ours}; "
                        "install the same version on every worker")


def run_tasks(fn: Callable, tasks: list, consume: Callable[[Iterable], None], *, backend: str = "loky",
              jobs: int = 1, scheduler: str | None = None, recycle: int | None = None, package: str = "common",
              error: Callable[[str], Exception] = RuntimeError) -> None:
    """``consume`` the results of ``fn(task)`` for every task, each as it comes (in any order).

    ``backend``: ``"loky"`` (this process for one job, else ``jobs`` loky processes) or
    ``"dask"`` (the workers of ``scheduler``, checked by :func:`check_dask_workers` for
    ``package``, else a local cluster of ``jobs`` one-thread processes). ``recycle``: the
    worker processes are replaced after this many tasks each, so that whatever a task leaks
    cannot accumulate (None: never). ``error``: the exception class of the messages.
    """
    if backend == "loky":
        _run_loky(fn, tasks, jobs, recycle, consume)
    elif backend == "dask" and scheduler:
        _run_on_scheduler(fn, tasks, scheduler, recycle, consume, package, error)
    elif backend == "dask":
        _run_local_dask(fn, tasks, jobs, recycle, consume)
    else:
        raise error(f"unknown backend {backend!r} ({', '.join(BACKENDS)})")


def _step(workers: int, recycle: int | None, n: int) -> int:
    """Tasks run between two recyclings of ``workers`` workers (all ``n`` without recycling)."""
    return max(n, 1) if recycle is None else max(workers, 1) * max(int(recycle), 1)


def _run_loky(fn, tasks: list, jobs: int, recycle: int | None, consume) -> None:
    """In this process (one job), else on joblib's loky workers."""
    from joblib import Parallel, delayed, parallel_config

    if jobs <= 1:
        consume(fn(t) for t in tasks)
        return
    from joblib.externals.loky import get_reusable_executor

    # the workers go when the tasks are done (or every `recycle` tasks each): idle ones would keep
    # their memory while the next step runs, and another command's pool would restart them
    step = _step(jobs, recycle, len(tasks))
    try:
        for i in range(0, len(tasks), step):
            with parallel_config(backend="loky", n_jobs=jobs):
                consume(Parallel(return_as="generator_unordered")(delayed(fn)(t) for t in tasks[i:i + step]))
            if i + step < len(tasks):
                get_reusable_executor().shutdown(wait=True, kill_workers=True)
    finally:
        if tasks:
            get_reusable_executor().shutdown(wait=True, kill_workers=True)


def _dask_batch(client, fn, tasks: list, consume) -> None:
    from dask.distributed import as_completed

    # the tasks go to the cluster's workers as they are (joblib's dask backend runs them
    # in this process when the cluster has a single thread); a lost worker's tasks are
    # rerun by the scheduler on the others
    consume(f.result() for f in as_completed(client.map(fn, tasks, pure=False)))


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


def _run_on_scheduler(fn, tasks: list, scheduler: str, recycle: int | None, consume, package: str, error) -> None:
    """On the workers of an external cluster: between batches of ``recycle`` tasks per worker
    its workers are restarted by their nannies (a lost worker's tasks go to the others)."""
    from dask.distributed import Client

    with Client(scheduler) as client:
        check_dask_workers(client, package, error)
        i = 0
        while i < len(tasks):
            workers = list(client.scheduler_info(n_workers=-1)["workers"])
            step = _step(len(workers), recycle, len(tasks))
            _dask_batch(client, fn, tasks[i:i + step], consume)
            i += step
            if i < len(tasks):
                _restart_dask_workers(client)


def _run_local_dask(fn, tasks: list, jobs: int, recycle: int | None, consume) -> None:
    """On a fresh local cluster every ``recycle`` tasks per worker, as the loky workers are
    replaced, so that whatever a task leaks cannot accumulate."""
    from dask.distributed import Client, LocalCluster

    step = _step(jobs, recycle, len(tasks))
    for i in range(0, len(tasks), step):
        with LocalCluster(n_workers=max(jobs, 1), threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            _dask_batch(client, fn, tasks[i:i + step], consume)
