"""Render and build settings declared once (datagen.settings) and what reads them: the
``render`` / ``build`` command lines, the catalogue's ``render`` blocks, the build's plan hash.

The expected values of the command and catalogue tables are what the code the declarations
replaced (hand-written parsers, ``RENDER_KEYS`` with ``validate_entry``,
``limits.check_render_settings``) gave for the same argument lists and entries: the settings
the work received, the plan hashes, the error lines. Where that code failed with a
traceback or accepted a value of the wrong type, the table says so and gives the new answer.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from datagen import build as B
from datagen.build import builder
from datagen.build.planning import _plan_hash
from datagen import __main__ as cli
from common.errors import InputError
from common.options import check_values, declared, help_text, problem
from datagen.settings import (BLOCK_KEYS, RENDER_KEYS, BuildCommand, BuildOptions, BuildSettings, CapsOptions,
                              GTConfig, RenderCommand, RenderConfig, SettingError, read_render_block)

#: ``RenderConfig().to_dict()`` of the code the declarations replaced.
OLD_DEFAULT = {
    "views": 8, "resolution": 256, "spp": 16, "sampler": "multijitter", "points": 100000,
    "elevation_range": [-30.0, 60.0], "raycast_check": True, "check_stride": 4,
    "gt": {"method": "dense", "U": 50, "density": 4.0, "min_points": 100000, "max_points": 2000000, "filter": False,
           "tolerance": 0.01, "votes": 7, "iterations": 2, "plane_correction": True, "max_correction": 0.02,
           "centre_tolerance": 0.01, "edge_rays": True, "edge_tolerance": 0.02},
}


#: What the fixed-view edge rule (``gt.fixed_edges``, ``gt.coverage_rays``, added after that code)
#: adds to its defaults; ``fixed_edges: centre`` is the rule of that code, and keeps its plan hashes.
FIXED_EDGES = {"fixed_edges": "coverage", "coverage_rays": 4}


def _with(changes: dict, base: dict | None = None) -> dict:
    out = json.loads(json.dumps(DEFAULT if base is None else base))
    for k, v in changes.items():
        if isinstance(v, dict):
            out[k].update(v)
        else:
            out[k] = v
    return out


#: ``RenderConfig().to_dict()`` now: the previous code's, with the fixed-view edge rule.
DEFAULT = _with({"gt": FIXED_EDGES}, OLD_DEFAULT)


def _centre(d: dict) -> dict:
    """A settings dict (or catalogue render block) with ``gt.fixed_edges: centre``, the previous code's rule."""
    return {**d, "gt": {**(d.get("gt") or {}), "fixed_edges": "centre"}}


def test_render_config_is_what_it_was():
    assert RenderConfig().to_dict() == DEFAULT
    centre = RenderConfig(gt=GTConfig(fixed_edges="centre")).to_dict()
    assert {**centre, "gt": {k: v for k, v in centre["gt"].items() if k not in FIXED_EDGES}} == OLD_DEFAULT
    assert RENDER_KEYS == ("views", "resolution", "spp", "points", "elevation_range", "U", "shard_size", "seed")


class _Captured(BaseException):
    pass


@pytest.fixture
def capture(monkeypatch):
    """cli.main with the work replaced: a render's config and seed, a build's plan (nothing renders)."""
    import datagen.mitsuba
    import datagen.render

    got: dict = {}

    class _Mesh:
        degraded = ()

    def mesh_for_ref(ref, strict=False):
        got["strict_materials"] = strict
        return _Mesh()

    def render_model(mesh, cfg, seed, scene=None):
        got.update(render=cfg.to_dict(), seed=seed)
        raise _Captured

    def build_locked(out, plan, options):
        got.update(cfg_dict=plan.render, build_seed=plan.seed, shard_size=plan.shard_size,
                   strict_materials=plan.strict_materials, progress=not options.quiet,
                   **{k: getattr(options, k) for k in ("jobs", "backend", "scheduler", "recycle")})
        got["hashes"] = plan.hashes()
        raise _Captured

    monkeypatch.setattr(B, "mesh_for_ref", mesh_for_ref)
    monkeypatch.setattr(datagen.render, "render_model", render_model)
    monkeypatch.setattr(datagen.mitsuba, "select_variant", lambda *a: "scalar_rgb")
    monkeypatch.setattr(builder, "_build_locked", build_locked)
    for cap in ("DENSEPC_MAX_FACES", "DENSEPC_MAX_IMAGE_PIXELS", "DENSEPC_MAX_MESH_BYTES"):
        monkeypatch.setenv(cap, "1")  # (recorded, so that what the command sets is undone afterwards)
        monkeypatch.delenv(cap)

    def run(argv):
        got.clear()
        try:
            rc = cli.main([str(a) for a in argv])
        except _Captured:
            return dict(got)
        return rc

    return run


# argv after ``render procedural/chair/0 --out OUT``, the settings changed from DEFAULT, the seed
RENDER_ACCEPTED = [
    ([], {}, 0),
    (["--views", "2", "--res", "64", "--spp", "8", "--points", "5000"],
     {"views": 2, "resolution": 64, "spp": 8, "points": 5000}, 0),
    (["--sampler", "stratified", "--spp", "25"], {"sampler": "stratified", "spp": 25}, 0),
    (["--gt", "paper", "--U", "10"], {"gt": {"method": "paper", "U": 10}}, 0),
    (["--gt", "raycast"], {"gt": {"method": "raycast"}}, 0),
    (["--check-stride", "1"], {"check_stride": 1}, 0),
    (["--check-stride", "256"], {"check_stride": 256}, 0),
    (["--res", "8"], {"resolution": 8}, 0),
    (["--views", "64"], {"views": 64}, 0),
    (["--U", "256"], {"gt": {"U": 256}}, 0),
    (["--points", "10000000"], {"points": 10000000}, 0),
    (["--seed", "7"], {}, 7),
]

_R = ["render", "procedural/chair/0", "--out", "OUT"]
_B = ["build", "smoke", "--out", "OUT"]

# argv (OUT: a new folder) and the error line
REFUSED = [
    ([*_R, "--sampler", "stratified", "--spp", "20"],
     "render settings: spp 20 with the stratified sampler would render 25 samples per pixel; ask for that number"),
    ([*_R, "--sampler", "ldsampler", "--spp", "20"],
     "render settings: spp 20 with the ldsampler sampler would render 64 samples per pixel; ask for that number"),
    ([*_R, "--check-stride", "0"], "--check-stride: must be in 1..256, got 0"),
    ([*_R, "--res", "0"], "--res: must be in 8..2048, got 0"),
    ([*_R, "--res", "2049"], "--res: must be in 8..2048, got 2049"),
    ([*_R, "--views", "-1"], "--views: must be in 1..64, got -1"),
    ([*_R, "--views", "x"], "--views: expected an integer, got 'x'"),
    ([*_R, "--U", "0"], "--U: must be in 1..256, got 0"),
    ([*_R, "--U", "257"], "--U: must be in 1..256, got 257"),
    ([*_R, "--spp", "4097"], "--spp: must be in 1..4096, got 4097"),
    ([*_R, "--points", "0"], "--points: must be in 1..10000000, got 0"),
    ([*_R, "--seed", "-1"], "--seed: must be in 0..9223372036854775807, got -1"),
    ([*_R, "--seed", str(2**63)], "--seed: must be in 0..9223372036854775807, got 9223372036854775808"),
    ([*_R, "--sampler", "sobol"],
     "--sampler: invalid choice: 'sobol' (choose from 'independent', 'stratified', 'multijitter', 'ldsampler')"),
    ([*_R, "--gt", "foo"], "--gt: invalid choice: 'foo' (choose from 'dense', 'paper', 'raycast')"),
    ([*_R, "--max-faces", "0"], "--max-faces: must be in 1.., got 0"),
    ([*_R, "--colour", "red"], "python -m datagen: unrecognized arguments: --colour red"),
    ([*_R, "--resolution", "64"], "python -m datagen: unrecognized arguments: --resolution 64"),
    (["render", "procedural/chair/0"], "python -m datagen render: the following arguments are required: --out"),
    ([*_B, "--jobs", "0"], "--jobs: must be in 1..1024, got 0"),
    ([*_B, "--jobs", "1025"], "--jobs: must be in 1..1024, got 1025"),
    ([*_B, "--jobs", "many"], "--jobs: expected an integer, got 'many'"),
    ([*_B, "--limit", "0"], "--limit: must be in 1.., got 0"),
    ([*_B, "--limit", "-3"], "--limit: must be in 1.., got -3"),
    ([*_B, "--backend", "foo"], "--backend: invalid choice: 'foo' (choose from 'loky', 'dask')"),
    (["build", "smoke"], "python -m datagen build: the following arguments are required: --out"),
    (["build", "--out", "OUT"], "python -m datagen build: the following arguments are required: name"),
]


@pytest.mark.parametrize("argv, changes, seed", RENDER_ACCEPTED)
def test_render_command_settings(tmp_path, capture, argv, changes, seed):
    got = capture(["render", "procedural/chair/0", "--out", tmp_path / "o", *argv])
    assert got == {"render": _with(changes), "seed": seed, "strict_materials": False}


def test_render_command_other_options(tmp_path, capture, monkeypatch):
    import os

    spec = {}
    real = B.parse_model_spec
    monkeypatch.setattr(B, "parse_model_spec", lambda s, root=None: spec.update(root=root) or real(s, root))
    got = capture(["render", "procedural/chair/0", "--out", tmp_path / "o", "--strict-materials", "--force",
                   "--root", tmp_path, "--max-faces", "10000000", "--max-texture-pixels", "5",
                   "--max-mesh-bytes", "7"])
    assert got["strict_materials"] is True and spec["root"] == str(tmp_path)
    assert {k: os.environ[k] for k in ("DENSEPC_MAX_FACES", "DENSEPC_MAX_IMAGE_PIXELS", "DENSEPC_MAX_MESH_BYTES")} \
        == {"DENSEPC_MAX_FACES": "10000000", "DENSEPC_MAX_IMAGE_PIXELS": "5", "DENSEPC_MAX_MESH_BYTES": "7"}


@pytest.mark.parametrize("argv, line", REFUSED)
def test_command_refusals(tmp_path, capture, capsys, argv, line):
    assert capture([tmp_path / "o" if a == "OUT" else a for a in argv]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == f"error: {line}"
    assert not (tmp_path / "o").exists()


# the smoke dataset of data_manifest.yaml as the previous code planned it, with the fixed-view edge rule
# (coverage) since; the previous code's hashes, which fixed_edges: centre keeps, are PACKAGE_PLANS'
SMOKE = {"cfg_dict": _with({"views": 2, "resolution": 32, "spp": 4, "points": 2000}), "build_seed": 0, "shard_size": 4,
         "hashes": ["1f57ad8a96a1d13a", "8e163f5d2a5592a8"]}
BUILD_DEFAULTS = {"jobs": 1, "backend": "loky", "scheduler": None, "progress": True, "recycle": 8,
                  "strict_materials": False}


def test_build_command(tmp_path, capture):
    got = capture(["build", "smoke", "--out", tmp_path / "o"])
    assert got == {**SMOKE, **BUILD_DEFAULTS}
    got = capture(["build", "smoke", "--out", tmp_path / "o", "--jobs", "3", "--backend", "dask", "--scheduler",
                   "tcp://x:1", "--limit", "2", "--quiet", "--strict-materials"])
    assert got == {**SMOKE, **BUILD_DEFAULTS, "jobs": 3, "backend": "dask", "scheduler": "tcp://x:1",
                   "progress": False, "strict_materials": True, "hashes": ["291da40e7f5560a9", "c292e249ce5c3c52"]}


BASE_BLOCK = {"views": 2, "resolution": 32, "spp": 4, "sampler": "multijitter", "points": 2000, "U": 50,
              "elevation_range": [-30, 60], "shard_size": 4, "seed": 0, "gt_method": "dense"}
BASE_CFG = _with({"views": 2, "resolution": 32, "spp": 4, "points": 2000})
_DROP = "drop"

# changes to BASE_BLOCK, then what the previous code gave: (settings changed from BASE_CFG, build seed, plan
# hash; the block with gt.fixed_edges: centre still gives it), and the plan hash of the default rule (coverage)
CATALOGUE_ACCEPTED = [
    ({}, {}, 0, "32fe9ac6cff70d2d", "33e3d2aed3e4a385"),
    ({"U": 30, "gt": {"U": 20}}, {"gt": {"U": 30}}, 0, "3e5c99cc161893b5", "1146bd06625aec21"),  # the top-level U wins
    ({"elevation_range": [-30, 60.5]}, {"elevation_range": [-30.0, 60.5]}, 0, "250991c8e438dcab", "e4db5b06141bbe33"),
    ({"gt": {"votes": 5, "density": 4, "tolerance": 0.02, "centre_tolerance": None}},
     {"gt": {"votes": 5, "density": 4, "tolerance": 0.02, "centre_tolerance": None}}, 0, "77360eb960521228",
     "52649743436f510f"),
    ({"gt_method": _DROP}, {}, 0, "32fe9ac6cff70d2d", "33e3d2aed3e4a385"),
    ({"sampler": _DROP}, {}, 0, "32fe9ac6cff70d2d", "33e3d2aed3e4a385"),
    ({"gt": None}, {}, 0, "32fe9ac6cff70d2d", "33e3d2aed3e4a385"),
    ({"gt_method": "paper"}, {"gt": {"method": "paper"}}, 0, "3edf98c5fb57b51c", "58a46c267231a073"),
    ({"gt_method": "raycast"}, {"gt": {"method": "raycast"}}, 0, "9af3dde68ef19d83", "d66f8014ac139ae7"),
    ({"sampler": "independent"}, {"sampler": "independent"}, 0, "49289ef4e1be07b6", "846b08e61f5dfddc"),
    ({"raycast_check": False}, {"raycast_check": False}, 0, "c1bbd81665a75b40", "592a65e0b10a230b"),
    ({"check_stride": 2}, {"check_stride": 2}, 0, "d73e670eb4a934aa", "3d355dbf36751fc9"),
    ({"seed": 5}, {}, 5, "9fb12306f381b74a", "ebffe9cc3cf507df"),
]

# changes to BASE_BLOCK, the field the error names and the rest of the line (the previous code's line
# named the same field; it gave the range errors only when the build planned, as "dataset 'c':
# render settings: views must be in 1..64, got 65", and raised a traceback where noted)
CATALOGUE_REFUSED = [
    ({"views": 0}, "render.views", "must be in 1..64, got 0"),
    ({"views": 65}, "render.views", "must be in 1..64, got 65"),
    ({"views": "8"}, "render.views", "must be an integer, got '8'"),
    ({"views": 8.0}, "render.views", "must be an integer, got 8.0"),
    ({"views": True}, "render.views", "must be an integer, got True"),
    ({"resolution": 4}, "render.resolution", "must be in 8..2048, got 4"),
    ({"points": 10_000_001}, "render.points", "must be in 1..10000000, got 10000001"),
    ({"spp": 5000}, "render.spp", "must be in 1..4096, got 5000"),
    ({"U": _DROP}, "render.U", "is missing"),
    ({"U": _DROP, "gt": {"U": 20}}, "render.U", "is missing"),
    ({"seed": _DROP}, "render.seed", "is missing"),
    ({"elevation_range": _DROP}, "render.elevation_range", "is missing"),
    ({"U": 300}, "render.U", "must be in 1..256, got 300"),
    ({"gt_method": "foo"}, "render.gt_method", "must be one of dense, paper, raycast, got 'foo'"),  # (traceback)
    ({"gt_method": 3}, "render.gt_method", "must be a string, got 3"),
    ({"gt": {"nonsense": 1}}, "render.gt.nonsense", "is not a ground-truth setting"),  # (traceback)
    ({"foo": 1}, "render.foo", "is not a render setting"),  # (traceback)
    ({"check_stride": 0}, "render.check_stride", "must be in 1..256, got 0"),
    ({"check_stride": 300}, "render.check_stride", "must be in 1..256, got 300"),
    ({"check_stride": 2.0}, "render.check_stride", "must be an integer, got 2.0"),  # (accepted)
    ({"elevation_range": [10, -10]}, "render.elevation_range", "must be [lo, hi] with lo < hi, got [10, -10]"),
    ({"elevation_range": "x"}, "render.elevation_range", "must be a list of 2 numbers in -90..90, got 'x'"),
    ({"elevation_range": [-100, 10]}, "render.elevation_range", "must be a list of 2 numbers in -90..90"),
    ({"sampler": "sobol"}, "render.sampler", "must be one of independent, stratified, multijitter, ldsampler"),
    ({"sampler": "stratified", "spp": 20}, "render:", "spp 20 with the stratified sampler would render 25"),
    ({"seed": -1}, "render.seed", "must be in 0.., got -1"),
    ({"shard_size": 0}, "render.shard_size", "must be in 1..4096, got 0"),
    ({"shard_size": 5000}, "render.shard_size", "must be in 1..4096, got 5000"),
]


def _catalogue(tmp_path, changes) -> str:
    render = {**BASE_BLOCK, **changes}
    render = {k: v for k, v in render.items() if v != _DROP}
    data = {"schema_version": 1, "datasets": {"c": {
        "description": "a case", "source": {"type": "procedural", "seed": 0, "per_category": 2},
        "categories": {"seen": ["chair", "table"]},
        "splits": {"rule": "sha256", "test_fraction": 0.5, "val_fraction": 0.0, "unseen": "test"},
        "render": render}}}
    path = tmp_path / "cat.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.mark.parametrize("changes, settings, seed, plan_hash, coverage_hash", CATALOGUE_ACCEPTED)
def test_catalogue_render_blocks(tmp_path, capture, changes, settings, seed, plan_hash, coverage_hash):
    got = capture(["build", "c", "--catalogue", _catalogue(tmp_path, changes), "--out", tmp_path / "o"])
    assert got["cfg_dict"] == _with(settings, BASE_CFG)
    assert (got["build_seed"], got["shard_size"], got["hashes"]) == (seed, 4, [coverage_hash])
    # the previous code's rule, written in the block: the previous code's plan hash
    got = capture(["build", "c", "--catalogue", _catalogue(tmp_path, _centre(changes)), "--out", tmp_path / "o"])
    assert got["cfg_dict"] == _with(_centre(settings), BASE_CFG)
    assert (got["build_seed"], got["shard_size"], got["hashes"]) == (seed, 4, [plan_hash])


@pytest.mark.parametrize("changes, key, text", CATALOGUE_REFUSED)
def test_catalogue_render_block_refusals(tmp_path, capture, capsys, changes, key, text):
    path = _catalogue(tmp_path, changes)
    assert capture(["build", "c", "--catalogue", path, "--out", tmp_path / "o"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: catalogue {path}: dataset 'c': {key} "), err
    assert text in err[0]
    assert not (tmp_path / "o").exists()


# plan hashes of the package catalogue's procedural datasets, as the previous code gave them (first and last shard;
# the settings with gt.fixed_edges: centre, the rule of that code, still give them), and with the default rule
PACKAGE_PLANS = {
    "smoke": (8, ["7bc6f8849de13628", "91205c0e7657c31c"], ["1f57ad8a96a1d13a", "8e163f5d2a5592a8"]),
    "demo": (1284, ["f877e07c1e98042f", "027ad2143aaee62d"], ["1992b5dacb67c044", "158ad0e30f11c522"]),
    "procedural": (5680, ["381270d6ed80dede", "78ebca4f17867fee"], ["d9f0b20e5c7966b3", "a772c145913ba59d"]),
}


@pytest.mark.parametrize("name", sorted(PACKAGE_PLANS))
def test_the_package_catalogue_keeps_its_plan_hashes(name):
    """A resumed build of a folder the previous code wrote keeps its shards: the same settings (its rule,
    fixed_edges: centre), the same hashes. The default rule (coverage) makes other maps, hence other hashes."""
    from datagen.sources import catalogue_entry

    cfg, seed, size, refs = B.plan(catalogue_entry(name), name=name)
    chunks = [refs[i:i + size] for i in range(0, len(refs), size)]
    centre = [_plan_hash(_centre(cfg), seed, [r.key for r in c]) for c in (chunks[0], chunks[-1])]
    coverage = [_plan_hash(cfg, seed, [r.key for r in c]) for c in (chunks[0], chunks[-1])]
    assert (len(refs), centre, coverage) == PACKAGE_PLANS[name]


def test_a_strict_build_keeps_its_plan_hash():
    """strict_materials enters the hash only when set (the previous code's rule, now by the ``resume`` mark):
    the first shard of smoke built with strict materials, as the previous code hashed it (its rule, centre)."""
    from datagen.sources import catalogue_entry

    cfg, seed, size, refs = B.plan(catalogue_entry("smoke"), name="smoke")
    assert _plan_hash(_centre(cfg), seed, [r.key for r in refs[:size]], True) == "b0808d9cc1bbf064"
    assert _plan_hash(cfg, seed, [r.key for r in refs[:size]], True) == "046434f4c4535227"


# ----------------------------------------------------------------------------
# the declarations themselves


def _all_parsers():
    import importlib

    return sorted((name, importlib.import_module(module).build_parser()) for name, (module, _) in cli.COMMANDS.items())


def test_every_help_line_says_its_default_and_unit():
    for name, parser in _all_parsers():
        for a in parser._actions:
            if a.dest in ("help", "command") or not a.option_strings:
                continue
            assert "(default:" in a.help or "(required)" in a.help, (name, a.option_strings, a.help)
    assert all("(default:" in text for _, _, text in cli.FLAGS)  # python -m datagen -v
    for cls in (RenderCommand, RenderConfig, GTConfig, BuildCommand, BuildOptions, CapsOptions):
        for f, o in declared(cls):
            text = help_text(f, o)
            assert o.help.rstrip(".") in text.replace("%%", "%")
            if o.unit:
                assert f"[{o.unit}" in text, (cls.__name__, f.name, text)
            if o.cli and o.range:
                assert ".." in text, (cls.__name__, f.name, text)


def test_building_the_command_line_imports_neither_numba_nor_mitsuba():
    code = ("import importlib, sys; from datagen.__main__ import COMMANDS\n"
            "[importlib.import_module(module).build_parser() for module, _ in COMMANDS.values()]\n"
            "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'mitsuba', 'drjit', 'torch', "
            "'h5py') or m.startswith(('datagen.groundtruth', 'datagen.render', 'datagen.build')))\n"
            "assert not heavy, heavy")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]


def test_build_takes_the_declared_options():
    params = list(inspect.signature(B.build).parameters.values())
    assert [p.name for p in params] == ["name", "out", "options"] and params[2].default is None
    assert [f.name for f, o in declared(BuildOptions) if not o.cli] == ["entry", "recycle"]


def test_check_values_names_the_option_or_argument():
    check_values(BuildOptions, jobs=4, limit=None, recycle=1, backend="dask")
    for kw, culprit, text in [({"jobs": 0}, "--jobs", "must be in 1..1024, got 0"),
                              ({"jobs": True}, "--jobs", "must be an integer, got True"),
                              ({"limit": 0}, "--limit", "must be in 1.., got 0"),
                              ({"recycle": 0}, "recycle", "must be in 1.., got 0"),
                              ({"backend": "ray"}, "--backend", "must be one of loky, dask, got 'ray'")]:
        with pytest.raises(InputError) as e:
            check_values(BuildOptions, **kw)
        assert (e.value.culprit, e.value.problem) == (culprit, text)
    with pytest.raises(InputError, match="--jobs: must be in 1..1024, got 0"):
        B.check_build_args("never", BuildOptions(jobs=0))


def test_problem_reads_the_annotation_range_choices_and_check():
    assert problem(GTConfig, "centre_tolerance", None) is None  # float | None
    assert problem(GTConfig, "centre_tolerance", 1) is None  # an int is a number
    assert problem(GTConfig, "centre_tolerance", -0.5) == "must be in 0.., got -0.5"
    assert problem(GTConfig, "density", 0.0) == "must be in > 0.., got 0.0"
    assert problem(GTConfig, "density", float("nan")).startswith("must be a finite number")
    assert problem(GTConfig, "filter", 1) == "must be true or false, got 1"
    assert problem(GTConfig, "method", "exact") == "must be one of dense, paper, raycast, got 'exact'"
    assert problem(RenderConfig, "elevation_range", (0, 30)) is None
    assert problem(RenderConfig, "elevation_range", [0, 30, 60]).startswith("must be a list of 2 numbers")
    assert problem(RenderConfig, "elevation_range", [30, 0]) == "must be [lo, hi] with lo < hi, got [30, 0]"
    assert problem(BuildSettings, "seed", 2**70) is None
    with pytest.raises(KeyError):
        problem(RenderConfig, "gt", {})  # (no option: a nested mapping)


def test_every_block_key_is_declared_with_help():
    for key, (cls, name) in BLOCK_KEYS.items():
        f = next(f for f, _ in declared(cls) if f.name == name)
        assert f.metadata["option"].help
    assert {f.name for f in dataclasses.fields(RenderConfig)} - {"gt"} <= set(BLOCK_KEYS)


def test_read_render_block_keeps_values_as_written():
    """The plan hash is of the settings as the catalogue writes them (ints stay ints)."""
    cfg, keys = read_render_block({"gt": {"density": 4}, "check_stride": 2, "shard_size": 3, "seed": 1})
    d = cfg.to_dict()
    assert type(d["gt"]["density"]) is int and d["check_stride"] == 2 and keys == {"shard_size": 3, "seed": 1}
    with pytest.raises(SettingError, match=r"^render must be a mapping$"):
        read_render_block([1, 2])
    with pytest.raises(SettingError, match=r"^render\.gt must be a mapping"):
        read_render_block({"gt": 3})
    with pytest.raises(ValueError, match="check_stride"):
        RenderConfig.from_dict({"check_stride": 1.5})


def test_project_maps_takes_the_gt_settings():
    """project_maps(gt) is the projection, the see-through filter and the plane depth that gt asks for."""
    from common import camera
    from datagen.groundtruth import project_maps
    from datagen.groundtruth.filters import see_through_filter
    from datagen.groundtruth.planes import plane_depth
    from common.projection import project_points, project_points_centred

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(4000, 3)) * 0.2
    nrm = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    col = rng.uniform(size=(4000, 3))
    K, E = camera.intrinsics(24), camera.fixed_views()[:3]
    paper = GTConfig(method="paper", U=5, filter=True)
    d, _, i = project_maps(pts, col, K, E, 24, 24, paper)
    ref_d, ref_i = project_points(pts, K, E, 24, 24, 5)
    np.testing.assert_array_equal(d, ref_d)
    np.testing.assert_array_equal(i, ref_i)
    dense = GTConfig(U=6, filter=True, votes=6, centre_tolerance=0.02, max_correction=0.03)
    d, tex, i = project_maps(pts, col, K, E, 24, 24, dense, normals=nrm, texture_views=2)
    ref_d, ref_i = project_points_centred(pts, K, E, 24, 24, 6, 0.02)
    ref_d, ref_i, _ = see_through_filter(ref_d, ref_i, dense.tolerance, 6, dense.iterations)
    ref_d = plane_depth(ref_d, ref_i, pts, nrm, K, E, 0.03)
    np.testing.assert_array_equal(d, ref_d)
    np.testing.assert_array_equal(i, ref_i)
    assert tex.shape == (2, 24, 24, 3)
