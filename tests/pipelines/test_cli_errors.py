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

from common.files import folder_lock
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


# ----------------------------------------------------------------------------
# the options, declared once on dataclass fields (common.options)

FLAGS = {
    "demo": ["--out", "--fresh", "--size", "--jobs", "--backend", "--threads", "--only", "--from"],
    "paper": ["--shapenet", "--pix3d", "--out", "--fresh", "--dry-run", "--tiny", "--jobs", "--backend", "--scheduler",
              "--limit", "--epochs", "--device", "--only", "--from", "--list"],
}
UNITS = {"demo": ["[processes, 1..1024] (default: 2)", "[threads, 0..1024] (default: 0)", "(default: runs/demo)"],
         "paper": ["[processes, 1..1024] (default: 1)", "[models per category, 1..] (default: no limit)",
                   "[epochs, 1..1000000] (default: the preset's; 1 with --tiny)", "(required)"]}


@pytest.mark.parametrize("command", list(FLAGS))
def test_help_shows_every_option_with_its_default_and_unit(command, capsys):
    import importlib

    module = importlib.import_module(f"pipelines.commands.{command}")
    actions = [a for a in module.build_parser()._actions if a.option_strings and a.dest != "help"]
    assert sorted(s for a in actions for s in a.option_strings) == sorted(FLAGS[command])
    for a in actions:
        assert ("(required)" if a.required else "(default: ") in a.help, a.dest
    with pytest.raises(SystemExit) as e:
        module.main(["--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert text.count("(default: ") + text.count("(required)") == len(actions)
    for unit in UNITS[command]:
        assert unit in text, unit


def test_paper_options_are_the_config_fields():
    import dataclasses

    from common.options import declared, from_args
    from pipelines import paper
    from pipelines.commands.paper import build_parser

    cli = {f.name for f, o in declared(paper.PaperConfig) if o.cli}
    assert cli == {f.name for f in dataclasses.fields(paper.PaperConfig)} - {"preset"}
    args = build_parser().parse_args(["--shapenet", "S", "--out", "O", "--limit", "3", "--tiny",
                                            "--device", "cpu", "--from", "build-A"])
    assert from_args(paper.PaperConfig, args) == paper.PaperConfig(shapenet="S", out="O", limit=3, tiny=True,
                                                                   device="cpu")
    assert (args.start, args.only, args.list, args.fresh, args.dry_run) == ("build-A", None, False, False, False)


def test_demo_options_parse_to_the_demo_settings():
    from common.options import from_args
    from pipelines.commands import demo

    o = from_args(demo.DemoOptions, demo.build_parser().parse_args(["--size", "tiny", "--from", "stage2", "--jobs", "3"]))
    assert o == demo.DemoOptions(size="tiny", start="stage2", jobs=3)
    assert (o.out, o.threads, o.backend, o.fresh, o.only) == ("runs/demo", 0, "loky", False, None)
