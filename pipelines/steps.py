"""Named pipeline steps with skip-when-done, timing, peak memory and resume hints.

A pipeline is a list of :class:`Step` objects: each has a ``name``, a ``help`` line,
the ``task`` it belongs to, and three methods: ``run()`` does the work, ``done()`` says
whether its outputs are there (a step recorded as done is skipped only then), and
``estimate(measured)`` says what it would cost (an :class:`Estimate`, for a dry-run
plan). The steps of a task folder are made by :func:`pipelines.task.task_steps`.

``run_steps`` runs them in order under an
exclusive lock on ``OUT`` (:func:`common.files.folder_lock`), records each one's
status, wall time and peak memory in ``OUT/state.json`` (written atomically),
skips steps already recorded as done, and on a failure says which step failed
and the command that resumes: a step that fails on bad input (an expected failure,
:data:`common.errors.EXPECTED`) raises :class:`StepFailed`, one line and exit
status 2 through :func:`common.errors.run_command`; any other exception is a bug
and keeps its traceback. Each step runs in a forked process of its own (:func:`run_isolated`),
so that the pipeline's peak memory is its largest step's, not the sum of what all left behind. ``fresh`` first deletes what the pipeline wrote into
``OUT``, and only that (:func:`common.files.remove_owned_folder`).
"""

from __future__ import annotations

import json
import logging
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from common.errors import EXPECTED, InputError, one_line
from common.files import (LOCK_NAME, atomic_json, check_owned_folder, check_writable, folder_lock, remove_owned_folder,
                           remove_temporaries)

#: The state file of a pipeline folder: its presence marks a folder the pipeline wrote.
STATE = "state.json"

log = logging.getLogger(__name__)


@dataclass
class Estimate:
    """What a step would cost: ``items`` it handles, ``seconds``, ``bytes`` it writes and a ``note``
    saying how the figures were made."""

    items: int = 0
    seconds: float = 0.0
    bytes: float = 0.0
    note: str = ""


@dataclass(kw_only=True)
class Step:
    """One named step; subclasses implement :meth:`run` and, where they can, :meth:`done` and
    :meth:`estimate`."""

    name: str
    help: str
    task: str = ""
    """The task the step belongs to (its label in a plan)."""

    def run(self) -> object:
        raise NotImplementedError

    def done(self) -> bool:
        """Whether the step's outputs are there; the default trusts the state record."""
        return True

    def estimate(self, measured) -> Estimate:
        """What the step costs, from the measurements of a plan (``measured``); default: nothing."""
        return Estimate(note="negligible")


def peak_rss_mb() -> float:
    """Peak resident memory of this process and its finished children, MB."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 1024.0


def load_state(out: Path) -> dict:
    p = out / STATE
    if p.exists():
        try:
            state = json.loads(p.read_text())
            if isinstance(state, dict) and isinstance(state.get("steps"), dict):
                return state
            log.warning("%s is not a step record; starting its record anew", p)
        except (json.JSONDecodeError, UnicodeDecodeError):
            log.warning("%s is unreadable; starting its record anew", p)
    return {"steps": {}}


def save_state(out: Path, state: dict) -> None:
    atomic_json(out / STATE, state, indent=1, sort_keys=False)


class StepFailed(InputError):
    """A step that failed on bad input: ``error: <the step's error>: step <name> failed; ...`` (exit 2)."""


class StepCrashed(RuntimeError):
    """A step's process ended without a word (killed, or out of memory)."""


def openmp_started() -> str | None:
    """What may have started a GNU OpenMP thread pool in this process (torch once imported, numba
    once its parallel kernels ran), or None: libgomp kills a forked child that then uses OpenMP
    ("fork() called from a process already using GNU OpenMP"), so after that (a program that ran
    the nets itself, a test session) the steps run in this process."""
    if "torch" in sys.modules:
        return "torch is loaded"
    parallel = sys.modules.get("numba.np.ufunc.parallel")
    if parallel is not None and getattr(parallel, "_is_initialized", True):
        return "numba's threads are running"
    return None


def run_isolated(step: Step) -> None:
    """``step.run()`` in a forked process of its own, whose memory goes when the step ends: the
    steps share nothing but their files, and one process for all of them would keep each one's
    memory (the pipeline's peak was the sum of what the steps left behind, not the largest step).
    An exception of the step is raised here again (where it is not an expected failure, with the
    traceback of the step's process as a note). Where :func:`openmp_started`, the step runs here."""
    import multiprocessing
    import traceback

    why = openmp_started()
    if why:
        log.debug("step %s runs in this process (%s)", step.name, why)
        step.run()
        return
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)

    def child():
        recv.close()
        try:
            step.run()
            send.send(None)
        except BaseException as e:  # noqa: BLE001 - every failure goes back to the pipeline
            if not isinstance(e, (KeyboardInterrupt, OSError, *EXPECTED)):
                e.add_note("the traceback in the step's process:\n" + traceback.format_exc().rstrip())
            try:
                send.send(e)
            except Exception:  # an exception that does not pickle: its text
                send.send(RuntimeError(f"{type(e).__name__}: {e}"))
        finally:
            sys.stdout.flush()
            sys.stderr.flush()

    sys.stdout.flush()
    sys.stderr.flush()
    proc = ctx.Process(target=child, name=f"step {step.name}")
    proc.start()
    send.close()
    try:
        try:
            error = recv.recv()
        except EOFError:
            error = StepCrashed(f"the process of step {step.name!r} ended without a result "
                                f"(killed, or out of memory?)")
        proc.join()
    except BaseException:
        proc.join(timeout=30)
        if proc.is_alive():
            proc.terminate()
        raise
    finally:
        recv.close()
    if isinstance(error, StepCrashed) and proc.exitcode:
        error = StepCrashed(f"{error} exit status {proc.exitcode}")
    if error is not None:
        raise error


def check_steps(steps: list[Step], only: str | None = None, start: str | None = None) -> None:
    """``--only`` / ``--from`` must name steps; InputError naming the option."""
    names = [s.name for s in steps]
    for opt, n in (("--only", only), ("--from", start)):
        if n is not None and n not in names:
            raise InputError(opt, f"{n!r} is not a step; steps: {', '.join(names)}")


def run_steps(steps: list[Step], out: Path, resume_command: str, only: str | None = None,
              start: str | None = None, fresh: bool = False, owned=()) -> dict:
    """Run ``steps`` in order into ``out``; returns the state record.

    ``fresh``: first delete what an earlier run wrote into ``out``: a folder holding
    ``state.json`` and nothing but the names (glob patterns) ``owned``; anything else
    is refused with an InputError naming the folder and nothing is deleted.
    """
    out = Path(out)
    check_steps(steps, only, start)
    check_writable(out)
    if fresh and out.is_dir() and any(p.name != LOCK_NAME for p in out.iterdir()):
        check_owned_folder(out, STATE, owned)  # refused before a lock file is made in a foreign folder
    names = [s.name for s in steps]
    with folder_lock(out, "pipeline " + resume_command):
        if fresh:
            remove_owned_folder(out, STATE, owned, contents_only=True)
        remove_temporaries(out)
        return _run_locked(steps, out, resume_command, names, only, start)


def _run_locked(steps, out, resume_command, names, only, start) -> dict:
    state = load_state(out)
    t_all = time.perf_counter()
    selected = [s for s in steps if (only is None or s.name == only)]
    if start is not None:
        selected = selected[names.index(start):]
    for i, step in enumerate(selected, 1):
        rec = state["steps"].get(step.name, {})
        header = f"[{i}/{len(selected)}] {step.name}: {step.help}"
        if rec.get("status") == "done" and step.done() and only is None:
            print(f"{header} (done, {rec.get('seconds', 0):.0f} s earlier; skipped)", flush=True)
            continue
        print(header, flush=True)
        t = time.perf_counter()
        state["steps"][step.name] = {"status": "running"}
        save_state(out, state)
        try:
            run_isolated(step)
        except KeyboardInterrupt:
            state["steps"][step.name] = {"status": "interrupted", "seconds": time.perf_counter() - t}
            save_state(out, state)
            print(f"\ninterrupted in step {step.name!r}; resume with:\n  {resume_command}", file=sys.stderr)
            raise
        except Exception as e:
            state["steps"][step.name] = {"status": "failed", "seconds": time.perf_counter() - t,
                                         "error": f"{type(e).__name__}: {e}"}
            save_state(out, state)
            if isinstance(e, (OSError, *EXPECTED)):  # bad input: one line naming it
                raise StepFailed(one_line(e), f"step {step.name!r} failed; fix the cause and resume with: "
                                              f"{resume_command}") from e
            print(f"step {step.name!r} failed (a bug: traceback below); resume with:\n  {resume_command}",
                  file=sys.stderr)
            raise
        dt = time.perf_counter() - t
        state["steps"][step.name] = {"status": "done", "seconds": round(dt, 2), "peak_rss_mb": round(peak_rss_mb(), 1)}
        save_state(out, state)
        print(f"    {step.name} done in {dt:.1f} s", flush=True)
    state["total_seconds_this_run"] = round(time.perf_counter() - t_all, 2)
    state["peak_rss_mb"] = round(peak_rss_mb(), 1)
    save_state(out, state)
    return state
