"""pipelines.paper: the paper's figures (pipelines/paper_numbers.yaml against the paper's TeX), the dry-run
plan on fixture sources (pipelines.plan), and a tiny run of the chain (python -m pipelines paper).

Sources are tests.sourcefixtures trees (ShapeNetCore v2 and v1 with chair,
airplane and bed models; Pix3D). The plan's counts are checked against the
catalogue's split rule re-derived here (sha256 of the key, test below 0.2;
unseen categories and Pix3D all test).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

import pytest

pytest.importorskip("torch")

from pipelines import paper, plan  # noqa: E402
from pipelines.commands.paper import main as paper_main  # noqa: E402
from pipelines.comparison import paper_numbers  # noqa: E402
from tests.sourcefixtures import make_pix3d, make_shapenet_v1, make_shapenet_v2  # noqa: E402

SYNSETS = ("03001627", "02691156", "02818832")  # chair, airplane (seen), bed (unseen)
NAMES = {"03001627": "chair", "02691156": "airplane", "02818832": "bed"}
#: the paper's TeX: shared/reference/ in the folder that holds the repository
TEX = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "paper.tex"
NO_TEX = f"the paper's TeX is not at {TEX} (shared/reference/ beside the repository)"


def expected_counts(keys) -> dict:
    """{dataset folder: {category: {split: n}}} of the ShapeNet fixture by the documented rules."""
    seen = {"A/data": {"chair", "airplane"}, "B/data": {"chair"}}
    out = {"A/data": {}, "A/data-unseen": {}, "B/data": {}}
    for k in keys:
        cat = NAMES[k.split("/")[0]]
        u = int(hashlib.sha256(k.encode()).hexdigest()[:8], 16) / 2**32
        split = "test" if u < 0.2 else "train"
        for folder, cats in seen.items():
            if cat in cats:
                d = out[folder].setdefault(cat, {})
                d[split] = d.get(split, 0) + 1
        if cat == "bed":
            d = out["A/data-unseen"].setdefault(cat, {})
            d["test"] = d.get("test", 0) + 1
    return out


# ----------------------------------------------------------------------------
# the paper's figures


def test_paper_figures_checked_by_hand():
    published = paper_numbers()
    assert list(published) == ["tab:one-category", "tab:shapenet-seen", "tab:shapenet-unseen",
                               "tab:pix3d-seen-unseen", "tab:contribution", "tab:icp_imp", "tab:pix3d_dense"]
    seen = published["tab:shapenet-seen"]
    i = seen["methods"].index
    assert seen["rows"]["mean"][i("Ours-S_d+t")] == (3.91, 3.56)
    assert seen["rows"]["mean"][i("Ours-S_dt")] == (4.68, 4.26)
    assert seen["rows"]["mean"][i("3D-LMNet")] == (6.14, 3.59)
    assert seen["rows"]["airplane"][i("3D-R2N2")] == (None, 4.79)
    assert seen["rows"]["lamp"][i("Ours-S_d+t")] == (6.18, 5.65)
    un = published["tab:shapenet-unseen"]
    assert un["rows"]["mean"][un["methods"].index("Ours-S_d+t")] == (7.79, 5.52)
    assert un["rows"]["laptop"][un["methods"].index("3D-LMNet")] == (19.42, 5.21)
    pix = published["tab:pix3d-seen-unseen"]
    assert pix["seen"]["mean"][pix["methods"].index("Ours-S_d+t")] == (7.74, 6.53)
    assert pix["unseen"]["mean"][pix["methods"].index("Ours-S_d+t")] == (9.57, 8.07)
    assert pix["unseen"]["tool"][pix["methods"].index("OptMVS")] == (14.98, 11.27)
    contribution = published["tab:contribution"]
    assert contribution["multi"]["mean"] == (10.58, 3.91)
    assert contribution["single"]["chair"] == (9.04, 3.04)
    assert published["tab:one-category"]["Ours-S_d+t"] == 3.04
    assert published["tab:one-category"]["Lin et al."] == 3.53
    assert published["tab:icp_imp"]["Ours-S_d+t"] == (0.09, 0.29, 0.16, 0.16)
    assert len(seen["rows"]) == 14 and len(un["rows"]) == 7
    assert len(pix["seen"]) == 4 and len(pix["unseen"]) == 7


def test_paper_numbers_are_package_data():
    import tomllib

    pyproject = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    assert "paper_numbers.yaml" in pyproject["tool"]["setuptools"]["package-data"]["pipelines"]


def _numbers(x) -> list[float]:
    """Every number of a table of paper_numbers.yaml (None cells left out)."""
    if isinstance(x, dict):
        return [v for e in x.values() for v in _numbers(e)]
    if isinstance(x, (list, tuple)):
        return [v for e in x for v in _numbers(e)]
    return [x] if isinstance(x, (int, float)) else []


def _tex_tabular(label: str) -> str:
    """The body of the tabular just before ``\\label{label}`` in the paper's TeX."""
    tex = TEX.read_text()
    end = tex.index(f"\\label{{{label}}}")
    start = tex.rindex("\\begin{tabular}", 0, end)
    return tex[start:tex.index("\\end{tabular}", start)]


@pytest.mark.skipif(not TEX.is_file(), reason=NO_TEX)
def test_every_paper_number_is_in_its_tex_table():
    from collections import Counter

    for label, table in paper_numbers().items():
        tex = Counter(re.findall(r"\d+\.\d+", _tex_tabular(label)))
        ours = Counter(f"{v:.2f}" for v in _numbers(table))
        assert ours and not ours - tex, (label, ours - tex)


def _tex_rows(label: str) -> list[list[str]]:
    """The data rows of the tabular just before ``\\label{label}``: cells with \\textbf removed."""
    body = _tex_tabular(label).split("\\hline \\hline", 1)[1]
    rows = []
    for raw in body.split("\\\\"):
        line = re.sub(r"\\textbf\{([^}]*)\}", r"\1", raw)
        line = re.sub(r"\\(hline|Xhline\{[^}]*\})", "", line).strip()
        if line:
            rows.append([c.strip().replace("\x00", "\\&") for c in line.replace("\\&", "\x00").split("&")])
    return rows


def _cell(text: str):
    m = re.fullmatch(r"([\d.]+)?\s*(?:\(([\d.]+)\))?", text)
    assert m, text
    return tuple(None if g is None else float(g) for g in m.groups())


@pytest.mark.skipif(not TEX.is_file(), reason=NO_TEX)
def test_paper_figures_match_the_tex_everywhere():
    published = paper_numbers()
    for label in ("tab:shapenet-seen", "tab:shapenet-unseen"):
        rows = _tex_rows(label)
        assert len(rows) == len(published[label]["rows"])
        for r in rows:
            assert tuple(_cell(c) for c in r[1:]) == published[label]["rows"][r[0]], (label, r)
    for label in ("tab:pix3d-seen-unseen", "tab:pix3d_dense"):
        rows = _tex_rows(label)
        pix = published[label]
        flat = {**{k: v for k, v in pix["seen"].items() if k != "mean"}, "mean-seen": pix["seen"]["mean"],
                **{k + "*": v for k, v in pix["unseen"].items() if k != "mean"},
                "mean-unseen": pix["unseen"]["mean"]}
        assert len(rows) == len(flat)
        for r in rows:
            assert tuple(_cell(c) for c in r[1:]) == flat[r[0]], (label, r)
    rows = _tex_rows("tab:contribution")
    contrib = published["tab:contribution"]
    assert [(r[0], float(r[1]), float(r[2])) for r in rows] == \
        [(k, a, b) for k, (a, b) in list(contrib["multi"].items()) + list(contrib["single"].items())]
    rows = _tex_rows("tab:one-category")
    got = {r[0].replace("$S_{dt}$", "S_dt").replace("$S_{d+t}$", "S_d+t").replace("\\&", "&"): float(r[1])
           for r in rows}
    assert got == published["tab:one-category"]
    rows = _tex_rows("tab:icp_imp")
    assert {r[0].replace("$S_{d+t}$", "S_d+t"): tuple(float(c) for c in r[1:]) for r in rows} == \
        published["tab:icp_imp"]


# ----------------------------------------------------------------------------
# the plan


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    root = tmp_path_factory.mktemp("sources")
    v2 = make_shapenet_v2(root / "v2", synsets=SYNSETS)
    v1 = make_shapenet_v1(root / "v1", synsets=SYNSETS)
    p3 = make_pix3d(root / "pix3d")
    return {"v2": v2, "v1": v1, "pix3d": p3}


def test_dry_run_plan(sources, tmp_path, capsys):
    out = tmp_path / "out"
    rc = paper_main(["--shapenet", sources["v2"]["root"], "--pix3d", sources["pix3d"]["root"], "--out", str(out),
                     "--dry-run", "--tiny"])
    assert rc == 0
    text = capsys.readouterr().out
    plan = json.loads((out / "plan.json").read_text())
    assert sorted(p.name for p in out.iterdir()) == ["plan.json"]  # nothing else written
    want = expected_counts(sources["v2"]["keys"])
    pix = {}
    for k in sources["pix3d"]["kept_strict"]:  # slightly occluded photos dropped, as the paper
        cat = k.split("/")[1]
        pix.setdefault(cat, {"test": 0})["test"] += 1
    want["C/data"] = pix
    assert {f: d["counts"] for f, d in plan["datasets"].items()} == want
    cfg = paper.PaperConfig(shapenet=sources["v2"]["root"], out=str(out), pix3d=sources["pix3d"]["root"], tiny=True)
    steps = paper.make_steps(cfg)
    names = [s.name for s in steps]
    assert [s["name"] for s in plan["steps"]] == names
    assert [(s["task"], s["help"]) for s in plan["steps"]] == [(s.task, s.help) for s in steps]
    assert names[-1] == "tables" and [s.task for s in steps].count("C") == 5
    for n in names:
        assert re.search(rf"^{re.escape(n)}\s", text, re.M), n
    for s in plan["steps"]:
        assert math.isfinite(s["seconds"]) and s["seconds"] >= 0 and math.isfinite(s["bytes"]), s
    assert math.isfinite(plan["total_seconds"]) and plan["total_seconds"] > 0
    assert plan["datasets"]["A/data"]["bytes_per_model"] > 0
    assert plan["datasets"]["A/data"]["seconds_per_model"] > 0
    # the per-category table of the plan, e.g. the unseen beds: 3 test models
    assert re.search(r"^\s+bed\s+unseen\s+0\s+0\s+3$", text, re.M)
    assert "Pix3D" in text and "real photographs" in text and "1,024" in text
    assert "tiny smoke settings" in text


def test_plan_counts_shapenet_v1(sources):
    cfg = paper.PaperConfig(shapenet=sources["v1"]["root"], out="unused")
    listed = plan.plan_datasets(cfg)
    want = expected_counts(sources["v1"]["keys"])
    assert {f: v[0]["counts"] for f, v in listed.items()} == want
    assert listed["A/data"][0]["resolution"] == 256 and listed["A/data"][0]["views"] == 8  # the paper's settings


def test_bad_arguments(sources, tmp_path, capsys):
    base = ["--shapenet", sources["v2"]["root"], "--out", str(tmp_path / "o")]
    assert paper_main(base + ["--only", "no-such-step"]) == 2
    assert "not a step" in capsys.readouterr().err
    assert paper_main(["--shapenet", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert paper_main(base + ["--list"]) == 0
    assert "train-coord-good-A" in capsys.readouterr().out


# ----------------------------------------------------------------------------
# the chain, with tiny settings


def test_tiny_chain_runs_resumes_and_reports(sources, tmp_path, capsys):
    from pipelines.report import check_report

    out = tmp_path / "run"
    args = ["--shapenet", sources["v2"]["root"], "--out", str(out), "--tiny"]
    assert paper_main(args) == 0
    state = json.loads((out / "state.json").read_text())
    names = [s.name for s in paper.make_steps(paper.PaperConfig(shapenet=sources["v2"]["root"], out=str(out)))]
    assert [n for n in names if state["steps"][n]["status"] != "done"] == []
    for t in ("A", "B"):
        assert (out / t / "report.md").is_file()
        assert check_report(out / t) == []
    for f in ("A/runs/coord_good/model.ckpt", "A/runs/coord_bad/model.ckpt", "A/stage2/manifest.yaml",
              "A/eval/metrics.json", "A/eval-unseen/metrics.json", "A/oracle/metrics.json",
              "B/runs/mtdcn/model.ckpt", "B/eval/metrics.json", "A/predict/example_0.npz"):
        assert (out / f).is_file(), f
    good = json.loads((out / "A/runs/coord_good/config.json").read_text())["config"]
    bad = json.loads((out / "A/runs/coord_bad/config.json").read_text())["config"]
    assert (good["views"], bad["views"], good["preset"]) == ("all", "one", "paper")
    md = (out / "paper.md").read_text()
    ev = json.loads((out / "A/eval/metrics.json").read_text())
    ours = ev["groups"]["seen"]["mean"]["S_d+t"]
    assert f"{ours['cd']:.2f} ({ours['cd_icp']:.2f})" in md
    assert "| **mean over models** | 6.14 (3.59) | 4.68 (4.26) | 3.91 (3.56) |" in md
    # the other mean beside it: the paper's over categories from its rows, ours over categories
    assert "| mean over categories (paper's computed from its rows) | 6.44 (3.74) | 5.29 (4.73) | 4.31 (3.85) |" in md
    assert "| **mean over categories** | 10.37 (5.57) | 9.19 (7.06) | 7.79 (5.52) |" in md
    assert ev["groups"]["seen"]["mean_kind"] == "models"
    capsys.readouterr()
    # rerunning the same command resumes: every finished step is skipped, reports are rewritten
    assert paper_main(args) == 0
    text = capsys.readouterr().out
    assert "build-A: build shapenet13 into A/data (done" in text and "skipped" in text
    assert "train-mtdcn-B" in text and "    report-A done" in text
    # a step that fails says so and prints the command that resumes
    fresh = ["--shapenet", sources["v2"]["root"], "--out", str(tmp_path / "fresh"), "--tiny", "--only", "evaluate-B"]
    assert paper_main(fresh) == 2
    err = capsys.readouterr().err
    assert "evaluate-B" in err and "python -m pipelines paper " + " ".join(fresh) in err
