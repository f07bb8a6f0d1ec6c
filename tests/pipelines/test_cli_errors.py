"""``python -m pipelines demo|paper`` refuse each bad argument and bad folder with one line, exit 2.

Table-driven like tests/recon/test_cli_errors.py: each case names the command line (run
in a subprocess through tests/cliharness.py), the culprit the error line must name and
the paths that must not exist afterwards. ``--fresh`` deletes only what the pipeline
wrote: a folder holding anything foreign is refused and keeps every file.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from datagen.files import folder_lock
from tests.cliharness import assert_refused, refusal_tests, run


def _pipeline_folder(folder: Path, foreign: str | None = None) -> Path:
    """A folder as an earlier demo run leaves it (state.json, data/, report.md), plus a foreign file."""
    (folder / "data").mkdir(parents=True)
    (folder / "data" / "manifest.yaml").write_text("name: demo\n")
    (folder / "state.json").write_text(json.dumps({"steps": {"build": {"status": "done", "seconds": 1.0}}}))
    (folder / "report.md").write_text("# Report\n")
    if foreign:
        (folder / foreign).write_text("precious")
    return folder


def _cases(tmp: Path) -> dict:
    afile = tmp / "afile.txt"
    afile.write_text("not a folder")
    foreign = _pipeline_folder(tmp / "foreign", "thesis.tex")
    home = tmp / "home"  # a folder of the user's own files, no state.json: `--out . --fresh` there
    home.mkdir()
    (home / "notes.txt").write_text("precious")
    shapenet = tmp / "shapenet"
    shapenet.mkdir()
    out = tmp / "out"
    d = ["demo", "--size", "tiny", "--out", out]
    p = ["paper", "--shapenet", shapenet, "--out", out, "--tiny"]
    return {
        "demo_fresh_foreign_file": (["demo", "--size", "tiny", "--out", foreign, "--fresh"], str(foreign), ()),
        "demo_fresh_not_a_pipeline_folder": (["demo", "--size", "tiny", "--out", ".", "--fresh"], ".", (), home),
        "demo_jobs_0": ([*d, "--jobs", "0"], "--jobs", (out,)),
        "demo_threads_negative": ([*d, "--threads", "-1"], "--threads", (out,)),
        "demo_size_unknown": (["demo", "--size", "huge", "--out", out], "--size", (out,)),
        "demo_only_unknown": ([*d, "--only", "nosuch"], "--only", (out,)),
        "demo_from_unknown": ([*d, "--from", "nosuch"], "--from", (out,)),
        "demo_out_file": (["demo", "--size", "tiny", "--out", afile], str(afile), ()),
        "demo_out_under_file": (["demo", "--size", "tiny", "--out", afile / "demo"], str(afile / "demo"), ()),
        "demo_locked": (["demo", "--size", "tiny", "--out", tmp / "locked", "--only", "report"], str(tmp / "locked"),
                        (tmp / "locked" / "state.json", tmp / "locked" / "report.md")),
        # a step that fails on bad input (stage 2 without the build) is one line naming the file
        "demo_step_bad_input": ([*d[:-1], tmp / "nodata", "--only", "stage2"], str(tmp / "nodata" / "data"),
                                (tmp / "nodata" / "stage2",)),
        "paper_shapenet_missing": (["paper", "--shapenet", tmp / "nowhere", "--out", out], "--shapenet", (out,)),
        "paper_pix3d_file": ([*p, "--pix3d", afile], "--pix3d", (out,)),
        "paper_jobs_0": ([*p, "--jobs", "0"], "--jobs", (out,)),
        "paper_limit_0": ([*p, "--limit", "0"], "--limit", (out,)),
        "paper_limit_negative": ([*p, "--limit", "-2"], "--limit", (out,)),
        "paper_epochs_0": ([*p, "--epochs", "0"], "--epochs", (out,)),
        "paper_device_foo": ([*p, "--device", "foo"], "--device", (out,)),
        "paper_only_unknown": ([*p, "--only", "nosuch"], "--only", (out,)),
        "paper_out_file": (["paper", "--shapenet", shapenet, "--out", afile], str(afile), ()),
        "paper_fresh_foreign_file": (["paper", "--shapenet", shapenet, "--out", foreign, "--fresh"], str(foreign), ()),
        "unknown_command": (["paint"], "paint", ()),
    }


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pipelines-cli")
    cases = _cases(tmp)

    def one(case):
        args, _, _, *cwd = case
        return run("pipelines", *args, cwd=cwd[0] if cwd else None)

    with folder_lock(tmp / "locked", "test"), ThreadPoolExecutor(2) as pool:
        procs = dict(zip(cases, pool.map(one, cases.values())))
    return tmp, cases, procs


CASE_NAMES = [
    "demo_fresh_foreign_file", "demo_fresh_not_a_pipeline_folder", "demo_jobs_0", "demo_threads_negative",
    "demo_size_unknown", "demo_only_unknown", "demo_from_unknown", "demo_out_file", "demo_out_under_file",
    "demo_locked", "demo_step_bad_input",
    "paper_shapenet_missing", "paper_pix3d_file", "paper_jobs_0", "paper_limit_0", "paper_limit_negative",
    "paper_epochs_0", "paper_device_foo", "paper_only_unknown", "paper_out_file", "paper_fresh_foreign_file",
    "unknown_command",
]


test_refused_with_one_line, test_table_covers_every_case = refusal_tests(CASE_NAMES)


def test_fresh_kept_every_file_of_a_refused_folder(results):
    tmp, _, _ = results
    assert (tmp / "foreign" / "thesis.tex").read_text() == "precious"
    assert sorted(p.name for p in (tmp / "foreign").iterdir()) == ["data", "report.md", "state.json", "thesis.tex"]
    assert (tmp / "foreign" / "data" / "manifest.yaml").is_file()
    assert json.loads((tmp / "foreign" / "state.json").read_text())["steps"]["build"]["status"] == "done"
    assert sorted(p.name for p in (tmp / "home").iterdir()) == ["notes.txt"]


def test_a_failed_step_is_recorded_and_says_how_to_resume(results):
    tmp, _, procs = results
    line = assert_refused(procs["demo_step_bad_input"], "nodata")
    assert "step 'stage2' failed" in line and "python -m pipelines demo --out" in line
    state = json.loads((tmp / "nodata" / "state.json").read_text())
    assert state["steps"]["stage2"]["status"] == "failed"


def test_fresh_deletes_what_the_pipeline_wrote_and_only_that(tmp_path):
    out = _pipeline_folder(tmp_path / "demo")
    (out / "report_training.png").write_bytes(b"old picture")
    proc = run("pipelines", "demo", "--size", "tiny", "--out", out, "--fresh", "--only", "report")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not (out / "data").exists() and not (out / "report_training.png").exists()
    assert "Report" in (out / "report.md").read_text() and "# Report\n" != (out / "report.md").read_text()
    state = json.loads((out / "state.json").read_text())
    assert list(state["steps"]) == ["report"]  # the earlier record went with --fresh


def test_debug_shows_the_traceback(tmp_path):
    proc = run("pipelines", "demo", "--out", tmp_path / "x", "--jobs", "0", "--debug")
    assert proc.returncode != 0 and "Traceback" in proc.stderr
