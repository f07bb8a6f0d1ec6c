"""Each pipeline step runs in a process of its own (:func:`pipelines.steps.run_isolated`): its
failures come back as they were raised, a killed step is a one-line error, and what a step
allocates goes with its process; where torch or numba is loaded (this test session) a fork is
not safe and the step runs in the calling process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r'''
import json, os, resource, signal, sys
from dataclasses import dataclass
from common.errors import InputError
from pipelines.steps import Step, StepCrashed, run_isolated

@dataclass(kw_only=True)
class S(Step):
    what: str
    def run(self):
        if self.what == "input":
            raise InputError("--x", "bad value")
        if self.what == "bug":
            return {}["missing"]
        if self.what == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        block = bytearray(300 * 2**20)  # 300 MB touched in the step's process
        block[::4096] = b"x" * len(block[::4096])
        print("pid", os.getpid(), flush=True)

out = {"parent": os.getpid()}
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
run_isolated(S(name="big", help="", what="big"))
out["parent_grew_kb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
out["children_peak_kb"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
for what in ("input", "bug", "kill"):
    try:
        run_isolated(S(name=what, help="", what=what))
    except BaseException as e:
        out[what] = [type(e).__name__, str(e), (getattr(e, "__notes__", None) or [""])[0]]
print(json.dumps(out))
'''


def test_steps_run_in_their_own_process_and_fail_as_raised():
    r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    out = json.loads(lines[-1])
    assert lines[0].startswith("pid ") and int(lines[0].split()[1]) != out["parent"]  # another process
    assert out["parent_grew_kb"] < 100 * 1024 and out["children_peak_kb"] >= 300 * 1024  # the memory went there
    assert out["input"][:2] == ["InputError", "--x: bad value"]
    assert out["bug"][0] == "KeyError" and "the traceback in the step's process" in out["bug"][2]
    assert out["kill"][0] == "StepCrashed" and "'kill' ended without a result" in out["kill"][1]
    assert "exit status -9" in out["kill"][1]


def test_where_torch_is_loaded_the_step_runs_here(tmp_path):
    import torch  # noqa: F401 - the condition under test

    from pipelines.steps import Step, run_isolated

    seen = []

    class S(Step):
        def run(self):
            seen.append(os.getpid())

    run_isolated(S(name="here", help=""))
    assert seen == [os.getpid()]
