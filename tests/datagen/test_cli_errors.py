"""Every datagen command refuses each bad argument and bad file with one line, exit 2, no traceback.

Table-driven: each case names the command line (run in a subprocess through
tests/cliharness.py), the culprit the error line must name, and the paths that must
not exist afterwards. The subprocesses run a few at a time, once per module; each
parametrised test checks one case.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from tests.cliharness import refusal_tests, run
from tests.shardfixtures import as_schema_1, make_fake_build

PIX3D_CATALOGUE = """datasets:
  p3:
    description: Pix3D records for the refusal tests
    source: {type: pix3d, root: null}
    categories: {seen: [chair], unseen: []}
    splits: {rule: fixed-test}
    render: {views: 1, resolution: 32, points: 100, spp: 4}
"""


def _pix3d(root: Path, record: dict) -> Path:
    root.mkdir(parents=True)
    for rel in ("img/chair/a.png", "mask/chair/a.png", "model/chair/m/model.obj"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(b"x")
    base = {"img": "img/chair/a.png", "mask": "mask/chair/a.png", "model": "model/chair/m/model.obj",
            "category": "chair", "truncated": False, "occluded": False}
    (root / "pix3d.json").write_text(json.dumps([{**base, **record}]))
    return root


def _cases(tmp: Path) -> dict:
    """name -> (args, culprit, paths that must not be left)."""
    build = make_fake_build(tmp / "build", n_models=4, views=2, res=16)
    broken = make_fake_build(tmp / "broken", n_models=4, views=2, res=16)
    shard = broken / "shard-00000.h5"
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 3])
    old = as_schema_1(make_fake_build(tmp / "old", n_models=4, views=2, res=16))
    malformed = make_fake_build(tmp / "malformed", n_models=4, views=2, res=16)
    text = (malformed / "manifest.yaml").read_text()
    (malformed / "manifest.yaml").write_text(text.replace("  rows: 2\n", "  rows: two\n", 1))
    afile = tmp / "afile.txt"
    afile.write_text("not a folder")
    foreign = tmp / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    (foreign / "manifest.yaml").write_text("name: x\nshards: []\n")
    # a non-UTF-8 mesh file name and an OBJ whose MTL path is a symlink loop
    bad_name = os.fsencode(tmp) + b"/m\xff.obj"
    with open(bad_name, "wb") as fh:
        fh.write(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    loop = tmp / "loop"
    loop.mkdir()
    (loop / "m.obj").write_text("mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl x\nf 1 2 3\n")
    os.symlink("b.mtl", loop / "a.mtl")
    os.symlink("a.mtl", loop / "b.mtl")
    import yaml

    cat = tmp / "pix3d.yaml"  # the package catalogue's defaults, one Pix3D dataset
    defaults = yaml.safe_load((Path(__file__).resolve().parents[2] / "data_manifest.yaml").read_text())["defaults"]
    cat.write_text(yaml.safe_dump({"defaults": defaults}) + PIX3D_CATALOGUE)
    p3_types = _pix3d(tmp / "p3types", {"img": 7})
    p3_escape = _pix3d(tmp / "p3escape", {"model": "../../etc/passwd"})
    out = tmp / "out"
    r = ["render", "procedural/chair/0", "--out", out]
    b = ["build", "demo", "--out", out]
    return {
        "verify_file": (["verify", afile], str(afile), ()),
        "verify_missing": (["verify", tmp / "nothere"], "nothere", ()),
        "inspect_file": (["inspect", afile], str(afile), ()),
        "inspect_unknown_key": (["inspect", build, "--key", "no/such"], "--key", ()),
        "inspect_unreadable_shard": (["inspect", broken], "shard-00000.h5", ()),
        "inspect_png_folder": (["inspect", build, "--png", tmp], "--png", ()),
        "inspect_schema_1": (["inspect", old], "rebuild the folder: python -m datagen build fake --out NEW_FOLDER",
                             ()),
        "inspect_malformed_manifest": (["inspect", malformed], "manifest.yaml: field shards[0].rows", ()),
        "export_schema_1": (["export", old, "--key", "x", "--out", out], "schema_version 1", (out,)),
        "build_into_schema_1": (["build", "demo", "--out", old], "python -m datagen build fake", ()),
        "export_unreadable_shard": (["export", broken, "--key", "x", "--out", out], "shard-00000.h5", (out,)),
        "export_unknown_key": (["export", build, "--key", "no/such", "--out", out], "--key", (out,)),
        "export_out_file": (["export", build, "--key", "x", "--out", afile], str(afile), ()),
        "build_unknown_dataset": (["build", "no_such_dataset", "--out", out], "no_such_dataset", (out,)),
        "build_missing_source_root": (["build", "demo", "--out", out, "--source-root", tmp / "nowhere"],
                                      "--source-root", (out,)),
        "build_limit_0": ([*b, "--limit", "0"], "--limit", (out,)),
        "build_limit_negative": ([*b, "--limit", "-3"], "--limit", (out,)),
        "build_jobs_0": ([*b, "--jobs", "0"], "--jobs", (out,)),
        "build_jobs_text": ([*b, "--jobs", "many"], "--jobs", (out,)),
        "build_out_file": (["build", "demo", "--out", afile], str(afile), ()),
        "build_missing_catalogue": ([*b, "--catalogue", tmp / "none.yaml"], "--catalogue", (out,)),
        "build_pix3d_non_string": (["build", "p3", "--out", out, "--catalogue", cat, "--source-root", p3_types],
                                   "record 0", (out,)),
        "build_pix3d_leaves_root": (["build", "p3", "--out", out, "--catalogue", cat, "--source-root", p3_escape],
                                    "record 0", (out,)),
        "build_max_faces_0": ([*b, "--max-faces", "0"], "--max-faces", (out,)),
        "render_res_0": ([*r, "--res", "0"], "--res", (out,)),
        "render_res_huge": ([*r, "--res", "100000"], "--res", (out,)),
        "render_views_negative": ([*r, "--views", "-1"], "--views", (out,)),
        "render_U_0": ([*r, "--U", "0"], "--U", (out,)),
        "render_spp_huge": ([*r, "--spp", "1000000"], "--spp", (out,)),
        "render_points_0": ([*r, "--points", "0"], "--points", (out,)),
        "render_out_file": (["render", "procedural/chair/0", "--out", afile], str(afile), ()),
        "render_missing_mesh": (["render", tmp / "none.obj", "--out", out], "none.obj", (out,)),
        "render_non_utf8_name": (["render", os.fsdecode(bad_name), "--out", out], "m\\xff.obj", (out,)),
        "render_mtl_symlink_loop": (["render", loop / "m.obj", "--out", out, "--res", "16", "--views", "1"],
                                    "m.obj", (out,)),
        "render_force_foreign": ([*r[:-1], foreign, "--force"], str(foreign), ()),
        "render_not_empty": ([*r[:-1], foreign], str(foreign), ()),
        "unknown_command": (["paint"], "paint", ()),
    }


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    cases = _cases(tmp)
    with ThreadPoolExecutor(4) as pool:
        procs = dict(zip(cases, pool.map(lambda c: run("datagen", *c[0]), cases.values())))
    return tmp, cases, procs


CASE_NAMES = [
    "verify_file", "verify_missing", "inspect_file", "inspect_unknown_key", "inspect_unreadable_shard",
    "inspect_png_folder", "inspect_schema_1", "inspect_malformed_manifest", "export_schema_1",
    "build_into_schema_1", "export_unreadable_shard", "export_unknown_key", "export_out_file",
    "build_unknown_dataset", "build_missing_source_root", "build_limit_0", "build_limit_negative", "build_jobs_0",
    "build_jobs_text", "build_out_file", "build_missing_catalogue", "build_pix3d_non_string",
    "build_pix3d_leaves_root", "build_max_faces_0", "render_res_0", "render_res_huge", "render_views_negative",
    "render_U_0", "render_spp_huge", "render_points_0", "render_out_file", "render_missing_mesh",
    "render_non_utf8_name", "render_mtl_symlink_loop", "render_force_foreign", "render_not_empty",
    "unknown_command",
]


test_refused_with_one_line, test_table_covers_every_case = refusal_tests(CASE_NAMES)


def test_force_kept_the_foreign_folder(results):
    tmp, _, _ = results
    assert (tmp / "foreign" / "thesis.tex").read_text() == "precious"


def test_debug_shows_the_traceback(results):
    tmp, _, _ = results
    proc = run("datagen", "verify", tmp / "afile.txt", "--debug")
    assert proc.returncode != 0 and "Traceback" in proc.stderr
