"""Named pipeline steps with skip-when-done, timing, peak memory and resume hints.

A pipeline is a list of :class:`Step`. ``run_steps`` runs them in order,
records each one's status, wall time and peak memory in ``OUT/state.json``,
skips steps already recorded as done (unless ``fresh``), and on a failure
says which step failed and the command that resumes.
"""

from __future__ import annotations

import json
import logging
import resource
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

log = logging.getLogger(__name__)


@dataclass
class Step:
    name: str
    help: str
    run: Callable[[], object]
    done: Callable[[], bool] | None = None


def peak_rss_mb() -> float:
    """Peak resident memory of this process and its finished children, MB."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 1024.0


def load_state(out: Path) -> dict:
    p = out / "state.json"
    if p.exists():
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError:
            log.warning("%s is unreadable; starting its record anew", p)
    return {"steps": {}}


def save_state(out: Path, state: dict) -> None:
    p = out / "state.json"
    tmp = p.with_suffix(".json.partial")
    tmp.write_text(json.dumps(state, indent=1))
    tmp.replace(p)


class StepFailed(RuntimeError):
    pass


def run_steps(steps: list[Step], out: Path, resume_command: str, only: str | None = None,
              start: str | None = None) -> dict:
    """Run ``steps`` in order into ``out``; returns the state record."""
    out.mkdir(parents=True, exist_ok=True)
    state = load_state(out)
    names = [s.name for s in steps]
    for n in (only, start):
        if n is not None and n not in names:
            raise ValueError(f"unknown step {n!r}; steps: {', '.join(names)}")
    t_all = time.perf_counter()
    selected = [s for s in steps if (only is None or s.name == only)]
    if start is not None:
        selected = selected[names.index(start):]
    for i, step in enumerate(selected, 1):
        rec = state["steps"].get(step.name, {})
        header = f"[{i}/{len(selected)}] {step.name}: {step.help}"
        if rec.get("status") == "done" and (step.done is None or step.done()) and only is None:
            print(f"{header} (done, {rec.get('seconds', 0):.0f} s earlier; skipped)", flush=True)
            continue
        print(header, flush=True)
        t = time.perf_counter()
        state["steps"][step.name] = {"status": "running"}
        save_state(out, state)
        try:
            step.run()
        except KeyboardInterrupt:
            state["steps"][step.name] = {"status": "interrupted", "seconds": time.perf_counter() - t}
            save_state(out, state)
            print(f"\ninterrupted in step {step.name!r}; resume with:\n  {resume_command}", file=sys.stderr)
            raise
        except Exception as e:
            state["steps"][step.name] = {"status": "failed", "seconds": time.perf_counter() - t,
                                         "error": f"{type(e).__name__}: {e}"}
            save_state(out, state)
            traceback.print_exc()
            raise StepFailed(f"step {step.name!r} failed: {type(e).__name__}: {e}\n"
                             f"fix the cause and resume with:\n  {resume_command}") from e
        dt = time.perf_counter() - t
        state["steps"][step.name] = {"status": "done", "seconds": round(dt, 2), "peak_rss_mb": round(peak_rss_mb(), 1)}
        save_state(out, state)
        print(f"    {step.name} done in {dt:.1f} s", flush=True)
    state["total_seconds_this_run"] = round(time.perf_counter() - t_all, 2)
    state["peak_rss_mb"] = round(peak_rss_mb(), 1)
    save_state(out, state)
    return state
