"""Each pipeline step runs in a process of its own (:func:`pipelines.steps.run_isolated`): its
failures come back as they were raised, a killed step is a one-line error, and what a step
allocates goes with its process."""

from __future__ import annotations

import os
import resource
import signal
from dataclasses import dataclass

import pytest

from common.errors import InputError
from pipelines.steps import Step, StepCrashed, run_isolated


@dataclass(kw_only=True)
class _Step(Step):
    what: str
    path: str = ""

    def run(self):
        if self.what == "input":
            raise InputError("--x", "bad value")
        if self.what == "bug":
            return {}["missing"]
        if self.what == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        if self.what == "big":  # 300 MB touched in the step's process
            block = bytearray(300 * 2**20)
            block[::4096] = b"x" * len(block[::4096])
        with open(self.path, "w") as f:
            f.write(str(os.getpid()))


def test_a_step_runs_in_its_own_process_and_its_memory_goes_with_it(tmp_path):
    out = tmp_path / "pid"
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    run_isolated(_Step(name="big", help="", what="big", path=str(out)))
    assert int(out.read_text()) != os.getpid()
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 100 * 1024  # KB: not here
    assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss >= 300 * 1024  # the step's own peak


def test_failures_come_back_as_raised(tmp_path):
    with pytest.raises(InputError, match="--x: bad value"):
        run_isolated(_Step(name="input", help="", what="input"))
    with pytest.raises(KeyError) as e:
        run_isolated(_Step(name="bug", help="", what="bug"))
    assert "the traceback in the step's process" in e.value.__notes__[0] and "missing" in e.value.__notes__[0]
    with pytest.raises(StepCrashed, match="'kill' ended without a result .* exit status -9"):
        run_isolated(_Step(name="kill", help="", what="kill"))
