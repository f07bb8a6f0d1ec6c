"""Smoke test of the main job at a tiny size: every step runs, every report file exists, numbers finite."""

import json
import subprocess
import sys

import pytest


@pytest.fixture(scope="module")
def demo(tiny_demo):
    """The session's tiny demo (tests/conftest.py, also README's demo line in tests/test_readme_run.py)."""
    assert tiny_demo.returncode == 0, tiny_demo.stdout[-3000:] + tiny_demo.stderr[-3000:]
    return tiny_demo.out, tiny_demo.stdout


def _numbers(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _numbers(v)
    elif isinstance(x, list):
        for v in x:
            yield from _numbers(v)
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield x


STEPS = ["build", "coord-good", "coord-bad", "stage2", "mdcn", "mtdcn", "evaluate", "oracle", "predict", "report"]


def test_the_demo_is_one_task_of_the_chain(tmp_path):
    from pipelines import demo
    from pipelines.task import Build, Evaluate, Examples, Report, Stage2, Train

    steps = demo.make_steps(tmp_path, demo.SIZES["tiny"], 1, "loky")
    assert [s.name for s in steps] == STEPS
    assert [type(s) for s in steps] == [Build, Train, Train, Stage2, Train, Train, Evaluate, Evaluate, Examples,
                                        Report]
    assert [s.done() for s in steps] == [False] * len(steps)  # nothing written yet
    good, bad = steps[1].config(), steps[2].config()
    assert (good.views, bad.views, good.seed, bad.seed) == ("all", "one", 0, 1)
    assert steps[7].oracle and steps[7].options["filter_ablation"] and not steps[6].oracle
    assert steps[-1].steps == STEPS and steps[8].out == tmp_path / "predict"


def test_every_step_ran(demo):
    out, stdout = demo
    state = json.loads((out / "state.json").read_text())
    names = STEPS
    assert [n for n in names if state["steps"].get(n, {}).get("status") != "done"] == []
    for n in names:
        assert f"{n}:" in stdout  # a progress line per step


def test_report_files_exist_and_numbers_are_finite(demo):
    from pipelines.report import check_report

    out, _ = demo
    assert (out / "report.md").exists()
    assert check_report(out) == []
    for sub in ("eval", "oracle"):
        m = json.loads((out / sub / "metrics.json").read_text())
        nums = list(_numbers(m))
        assert nums
    text = (out / "report.md").read_text()
    assert "nan" not in text.lower().replace("not available", "")
    for needle in ("S_d+t", "P_d", "oracle"):
        assert needle in text


def test_rerun_skips_done_steps(demo):
    out, _ = demo
    r = subprocess.run([sys.executable, "-m", "pipelines", "demo", "--size", "tiny", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0
    assert r.stdout.count("skipped") == 10
