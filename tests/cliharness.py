"""Run a command of the package in a subprocess and check how it refuses bad input.

``assert_refused(proc, culprit, left=())``: exit status 2, exactly one line on stderr
that starts with ``error:`` and names ``culprit``, no traceback, and none of the
paths in ``left`` exists afterwards (nothing half-written left behind). Log lines
(``WARNING ...``/``INFO ...``) may precede the error line.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(module: str, *args, cwd=None, timeout: float = 180, env: dict | None = None) -> subprocess.CompletedProcess:
    """``python -m <module> <args>`` in a subprocess, output captured as text."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=cwd or ROOT, env=e,
                          capture_output=True, text=True, timeout=timeout)


def assert_refused(proc: subprocess.CompletedProcess, culprit: str, left=()) -> str:
    """Check the refusal (see the module doc); returns the error line."""
    err = proc.stderr
    assert "Traceback" not in err, err
    assert proc.returncode == 2, (proc.returncode, err[-2000:])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1, err[-2000:]
    assert culprit in errors[0], (culprit, errors[0])
    for p in left:
        assert not Path(p).exists(), f"{p} was left behind"
    return errors[0]


def refusal_tests(case_names):
    """The two tests every refusal table shares, for a module-scoped ``results`` fixture that
    returns ``(tmp, cases, procs, ...)`` with ``cases[name] = (args, culprit, left, ...)``:
    each case is refused with one line, and the table covers every named case."""
    import pytest

    @pytest.mark.parametrize("name", case_names)
    def test_refused_with_one_line(results, name):
        _, cases, procs = results[:3]
        args, culprit, left = cases[name][:3]
        assert_refused(procs[name], culprit, left)

    def test_table_covers_every_case(results):
        assert sorted(results[1]) == sorted(case_names)

    return test_refused_with_one_line, test_table_covers_every_case
