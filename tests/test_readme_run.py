"""Every command README.md shows runs here, on tiny inputs, and succeeds.

Each ``python -m datagen|recon|pipelines ...`` line of README's command blocks (found by
:func:`tests.test_readme_commands.readme_commands`, ``torchrun`` lines included) runs through its
package's command table (``<package>.__main__.main``) in one workspace folder, so that README's
relative paths (``data/demo``, ``runs/coord``, ``out/chair3``) are the paths the commands read and
write, one line's output the next line's input. What README leaves to the reader is put there
first (:func:`_workspace`): the mesh files it names, a ShapeNetCore v2 tree, a Pix3D tree, an image
and a photo with its mask. Only two kinds of change are made to a line, both listed below with
their reasons: README's absolute and placeholder paths are mapped into the workspace
(:data:`PATHS`), and options that size the work are set to small values (:data:`SIZES`: replaced
where the line gives the option, else added). A line that cannot run here runs in its
single-process, local form (:data:`LOCAL`); README's other command lines (the set-up, the test
suite, Dask's daemons) are listed with the reason in :data:`NOT_RUN`. An option renamed in the
code, a path convention changed, or a command that crashes, fails here.

The lines run in README's order, but for the dependencies between them (:data:`ORDER`: the
builds before the trainings that read them, stage 2 before the completion nets). The demo line
is the session's tiny demo (``tiny_demo`` of ``tests/conftest.py``, shared with
``tests/pipelines/test_demo.py``): the test checks that README's line, changed as below, is the
command that fixture ran.
"""

from __future__ import annotations

import importlib
import io
import os
import re
import shutil
import traceback
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.test_readme_commands import README, readme_commands

ROOT = Path(__file__).resolve().parents[1]

#: README's paths outside the workspace -> their stand-ins inside it (filled by :func:`_workspace`).
#: ``<id>`` is README's placeholder for a ShapeNet model id: a chair of the fixture tree.
PATHS = {
    "/data/ShapeNetCore.v2": "sources/ShapeNetCore.v2",    # tests.sourcefixtures.make_shapenet_v2
    "/shared/ShapeNetCore.v2": "sources/ShapeNetCore.v2",  # the same tree, as a cluster's shared copy
    "/shared/data/sn13": "shared/data/sn13",
    "/shared/runs/coord": "shared/runs/coord",
    "/data/pix3d": "sources/pix3d",                        # tests.pix3dfixture.make_pix3d_photos
}

#: Options that size the work, per command (``package command``): set to these values (the line's own
#: value replaced where it gives the option, else the option added; None: a flag).
SIZES = {
    # the demo's smoke size, as tests/pipelines/test_demo.py runs it (minutes -> seconds)
    "pipelines demo": {"--size": "tiny"},
    # one 32 x 32 view at 4 spp (a render of 8 views at 256 x 256 takes seconds, not the point here)
    "datagen render": {"--views": "1", "--res": "32", "--spp": "4", "--points": "1000"},
    # every build reads the test's catalogue: README's entries (demo, shapenet13, pix3d) with their
    # sources, splits and categories, at the smoke entry's render size and with fewer models
    # (:func:`_catalogue`); one worker: the workers' start-up costs more than the few models
    "datagen build": {"--catalogue": "catalogue.yaml", "--jobs": "1"},
    # two optimiser steps of a small net, two items a batch, no DataLoader processes; --preset paper
    # stays (its schedule and options are read), its nets are made small by --n-down / --base
    "recon train": {"--max-steps": "2", "--n-down": "2", "--base": "4", "--batch-size": "2", "--workers": "0"},
    # two models, a short ICP (the figures are not checked, only that the whole chain runs)
    "recon evaluate": {"--limit": "2", "--icp-iterations": "5", "--icp-sample": "200"},
    # the plan at the smoke settings (--tiny), measured on one model per category
    "pipelines paper": {"--limit": "1", "--tiny": None},
}

#: Lines that cannot run here as written: what they need, and the local form they run in instead.
LOCAL = {
    # torchrun starts several processes (--nproc_per_node 4; two nodes over c10d): the line's command
    # after "-m" runs in one process (DDP itself: tests/recon/test_ddp.py, marked slow), in a folder
    # of its own (:data:`NODE`): README shows it on a cluster, whose runs/coord is not the one "Train" wrote
    "torchrun": "one process: the command after -m, with the line's options, in NODE",
    # no GPU here: --device cuda -> cpu (the option stays, checked by the parser)
    "--device cuda": "--device cpu",
    # no scheduler at tcp://head:8786: --backend dask without --scheduler starts a local cluster of
    # --jobs workers (README, "Scale out")
    "--scheduler ADDRESS": "dropped",
}

#: README's other command lines (not a package's command), which this test does not run, and why.
NOT_RUN = {
    "bash scripts/setup.sh": "sets up a machine (a virtual environment, torch, apt packages): .ci/run runs it",
    ".venv/bin/python -m pytest": "the test suite itself",
    "dask scheduler": "a cluster's daemon; the Dask build runs on a local cluster instead (LOCAL)",
    "dask worker": "a cluster's daemon, as above",
}

#: The folder of the workspace the torchrun lines run in (a cluster node's checkout).
NODE = "node"

#: The order the lines run in (by their first words), README's order within each group.
ORDER = ("pipelines demo", "datagen render", "datagen build", "datagen verify", "datagen inspect",
         "datagen export", "recon train coord", "recon stage2", "recon train mdcn", "recon train mtdcn",
         "recon evaluate", "recon predict", "pipelines paper")


def _rank(argv_words: str) -> int:
    return next(i for i, group in enumerate(ORDER) if argv_words.startswith(group))


def _set(argv: list[str], option: str, value) -> list[str]:
    """``argv`` with ``option`` set to ``value`` (None: a flag, added once; ``...``: the option and its
    value removed)."""
    argv = list(argv)
    if value is None:
        return argv if option in argv else argv + [option]
    if option in argv:
        i = argv.index(option)
        if value is ...:
            return argv[:i] + argv[i + 2:]
        argv[i + 1] = str(value)
        return argv
    return argv if value is ... else argv + [option, str(value)]


def changed(package: str, argv: list[str], folder: Path, chair: str) -> list[str]:
    """README's ``argv`` (after ``-m PACKAGE``) with :data:`PATHS` (inside the workspace ``folder``),
    :data:`SIZES` and :data:`LOCAL` applied."""
    words = []
    for w in argv:
        for readme, here in PATHS.items():
            if w == readme or w.startswith(readme + "/"):
                w = str(folder / here) + w[len(readme):]
        words.append(w.replace("03001627/<id>", chair))
    for option, value in SIZES.get(f"{package} {words[0]}", {}).items():
        words = _set(words, option, value)
    if "--device" in words and words[words.index("--device") + 1] == "cuda":
        words = _set(words, "--device", "cpu")
    return _set(words, "--scheduler", ...)


def _catalogue() -> dict:
    """data_manifest.yaml with README's build entries at the smoke size: the smoke entry's render
    block, and for the procedural demo two seen categories (chair, table) of 4 models (README's
    ``procedural/chair/3`` is one) and one unseen (bed) of 2."""
    cat = yaml.safe_load((ROOT / "data_manifest.yaml").read_text(encoding="utf-8"))
    data = cat["datasets"]
    small = dict(data["smoke"]["render"])
    for name in ("demo", "shapenet13", "pix3d"):
        data[name]["render"] = {**data[name].get("render", {}), **small}
    data["demo"]["source"].update(per_category=4, per_category_unseen=2)
    data["demo"]["categories"] = {"seen": ["chair", "table"], "unseen": ["bed"]}
    return cat


def _workspace(folder: Path) -> dict:
    """What README's lines read and README leaves to the reader, at the paths README names."""
    from PIL import Image

    from tests import meshfixtures as mf
    from tests.pix3dfixture import make_pix3d_photos
    from tests.sourcefixtures import make_shapenet_v2

    folder.mkdir(parents=True)
    (folder / "catalogue.yaml").write_text(yaml.safe_dump(_catalogue(), sort_keys=False), encoding="utf-8")
    # "path/to/model.obj": a textured OBJ; "mine/thing/models/model.obj" with its materials complete
    # (the line asks for --strict-materials) under the root it names
    obj = mf.write_textured_obj(folder / "path" / "to", name="model")
    assert obj == folder / "path/to/model.obj", obj
    mf.write_textured_obj(folder / "mine" / "thing" / "models", name="model")
    sn = make_shapenet_v2(folder / PATHS["/data/ShapeNetCore.v2"])
    chair = next(k for k in sn["keys"] if k.startswith("03001627/"))
    p3 = make_pix3d_photos(folder / PATHS["/data/pix3d"], bad=False)
    record = next(iter(p3["photos"].values()))["record"]
    shutil.copy(folder / PATHS["/data/pix3d"] / record["img"], folder / "photo.jpg")
    shutil.copy(folder / PATHS["/data/pix3d"] / record["mask"], folder / "photo_mask.png")
    # "image.png": an object on a white background, at the nets' resolution (the smoke size, 32)
    yy, xx = np.mgrid[:32, :32]
    image = np.full((32, 32, 3), 255, np.uint8)
    image[(yy - 16) ** 2 / 100 + (xx - 16) ** 2 / 40 < 1] = (180, 60, 40)
    Image.fromarray(image).save(folder / "image.png")
    return {"chair": chair}


def _run(folder: Path, package: str, argv: list[str]) -> tuple[int, str]:
    """``python -m <package> <argv>`` through its command table, in ``folder``: (status, stdout); a
    crash is status 1 and its traceback, so that the lines after it still run."""
    table = importlib.import_module(f"{package}.__main__")
    here, out = Path.cwd(), io.StringIO()
    os.chdir(folder)
    try:
        with redirect_stdout(out):
            rc = table.main(argv)
    except SystemExit as e:  # (argparse's --help)
        rc = e.code if isinstance(e.code, int) else 1
    except Exception:
        rc = 1
        out.write(traceback.format_exc())
    finally:
        os.chdir(here)
    return rc, out.getvalue()


LINES = readme_commands()


def _ran_as_tiny_demo(words: list[str], demo) -> tuple[int, str]:
    """README's demo line, changed, is the command ``tiny_demo`` ran (its ``--out`` aside): its status."""
    ours = [demo.argv[i] if i and words[i - 1] == "--out" else w for i, w in enumerate(words)]
    if ours != demo.argv:
        return 1, f"tests/conftest.py's tiny_demo ran {demo.argv}, not {words}"
    return demo.returncode, demo.stdout + demo.stderr[-2000:]


@pytest.fixture(scope="session")
def readme_runs(tmp_path_factory, tiny_demo):
    """Every README line run once, in :data:`ORDER`: line -> (argv run, its folder, status, stdout)."""
    folder = tmp_path_factory.mktemp("readme") / "repo"
    ws = _workspace(folder)
    results = {}
    (folder / NODE).mkdir()
    for line, package, argv in sorted(LINES, key=lambda x: _rank(f"{x[1]} {' '.join(x[2])}")):
        words = changed(package, argv, folder, ws["chair"])
        where = folder / NODE if line.startswith("torchrun") else folder
        if package == "pipelines" and words[0] == "demo":
            results[line] = (words, where, *_ran_as_tiny_demo(words, tiny_demo))
        else:
            results[line] = (words, where, *_run(where, package, words))
    return results


@pytest.mark.parametrize("line", [line for line, _, _ in LINES], ids=[line for line, _, _ in LINES])
def test_readme_line_runs(readme_runs, line):
    """The line, changed as above, exits 0 and writes what its ``--out`` and ``--png`` name."""
    words, where, rc, out = readme_runs[line]
    assert rc == 0, f"{line}\n  ran as: {' '.join(words)}\n  in {where}\n{out[-2000:]}"
    for i, w in enumerate(words[:-1]):
        if w in ("--out", "--png") and words[0] != "demo":
            assert (where / words[i + 1]).exists(), f"{line}: wrote no {words[i + 1]}"


def test_each_substitution_is_used():
    """Every entry of the tables changes at least one README line (none is left over)."""
    words = [" ".join(argv) for _, _, argv in LINES]
    for readme in PATHS:
        assert any(readme in w for w in words), readme
    assert any(line.startswith("torchrun") for line, _, _ in LINES)
    assert any("--device cuda" in w for w in words) and any("--scheduler" in w for w in words)
    shown = {f"{pkg} {argv[0]}" for _, pkg, argv in LINES}
    assert set(SIZES) <= shown, set(SIZES) - shown


def test_readme_s_other_command_lines_are_the_listed_ones():
    """Each command line of README's indented blocks is a package's command (run above) or one of
    :data:`NOT_RUN`: a new kind of command line in README is noticed here."""
    shown, fenced = {line for line, _, _ in LINES}, False
    for raw in README.read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        fenced ^= raw.startswith("```")  # (the code examples: test_readme_examples.py)
        if fenced or not raw.startswith("    ") or not line or line.startswith(("#", "--", "-m ")):
            continue  # (continuation lines of a command start with its options)
        for part in re.split(r"\s{2,}#", line)[0].split("&&"):
            part = part.strip().rstrip("\\").strip()
            if part and not any(part.startswith(x) for x in NOT_RUN) and not any(part in s for s in shown):
                raise AssertionError(f"README shows {part!r}, which no test runs")
