"""Model sources: ShapeNet v1/v2, folders, procedural, Pix3D, splits, denylist, catalogue."""

from __future__ import annotations

import dataclasses
import hashlib
import random
import shutil
from pathlib import Path

import pytest
import trimesh
import yaml

from datagen import sources
from datagen.sources import catalogue, denylist
from datagen.sources import (
    PIX3D_SEEN,
    PIX3D_UNSEEN,
    SHAPENET_SEEN,
    SHAPENET_UNSEEN,
    CatalogueError,
    ModelRef,
    catalogue_entry,
    list_folder,
    list_pix3d,
    list_procedural,
    list_shapenet,
    load_catalogue,
    resolve_source,
    split_of,
)
from tests import sourcefixtures as fx

CHAIR, PLANE, UNKNOWN = "03001627", "02691156", fx.UNKNOWN_SYNSET


# ------------------------------------------------------------------ tables


def test_category_tables():
    assert len(SHAPENET_SEEN) == 13 and len(SHAPENET_UNSEEN) == 6
    assert SHAPENET_SEEN["chair"] == "03001627" and SHAPENET_SEEN["vessel"] == "04530566"
    assert SHAPENET_UNSEEN["train"] == "04468005" and SHAPENET_UNSEEN["bookshelf"] == "02871439"
    # every synset id is 8 digits and used once
    ids = list(sources.SYNSET_NAMES)
    assert all(len(s) == 8 and s.isdigit() for s in ids)
    assert len(set(SHAPENET_SEEN.values()) | set(SHAPENET_UNSEEN.values())) == 19
    assert sources.shapenet_synset("monitor") == "03211117"
    assert sources.shapenet_synset("watercraft") == "04530566"
    with pytest.raises(ValueError, match="unknown ShapeNet category 'spaceship'"):
        sources.shapenet_synset("spaceship")
    assert PIX3D_SEEN == ("chair", "sofa", "table") and len(PIX3D_UNSEEN) == 6


def test_modelref_is_hashable_and_round_trips():
    r = ModelRef("a/b", "chair", "train", extra={"bbox": [1, 2, 3, 4], "seed": 3})
    assert r.get("bbox") == (1, 2, 3, 4) and r.get("missing", 7) == 7
    assert hash(r) == hash(ModelRef.from_dict(r.to_dict()))
    assert ModelRef.from_dict(r.to_dict()) == r
    assert yaml.safe_load(yaml.safe_dump(r.to_dict())) == r.to_dict()  # plain data
    with pytest.raises(ValueError, match="split must be one of"):
        ModelRef("a/b", "chair", "training")


# ---------------------------------------------------------------- ShapeNet


@pytest.mark.parametrize("version", ["v1", "v2"])
@pytest.mark.parametrize("with_taxonomy", [True, False])
def test_list_shapenet_layouts(tmp_path, version, with_taxonomy):
    make = fx.make_shapenet_v1 if version == "v1" else fx.make_shapenet_v2
    info = make(tmp_path, with_taxonomy=with_taxonomy)
    skipped = []
    refs = list_shapenet(tmp_path, skipped=skipped)
    assert [r.key for r in refs] == info["keys"]  # stray files and the empty model skipped, sorted
    assert [Path(p).name for p, _ in skipped] == [info["empty"].split("/")[1]]
    assert "no mesh file" in skipped[0][1]
    by_syn = {r.synset: r.category for r in refs}
    assert by_syn[CHAIR] == "chair" and by_syn[PLANE] == "airplane"
    # unknown synset: taxonomy's first word if present, else the synset id
    assert by_syn[UNKNOWN] == ("widget" if with_taxonomy else UNKNOWN)
    for r in refs:
        assert r.get("version") == version and r.get("model_id") == r.key.split("/")[1]
        assert Path(r.root) == tmp_path / r.key
        expected = ("models/model_normalized.obj" if version == "v2" else "model.obj")
        assert Path(r.path) == tmp_path / r.key / expected
        assert r.split == split_of(r.key)


def test_shapenet_auto_detects_per_model_and_forced_version(tmp_path):
    fx.make_shapenet_v2(tmp_path / "v2", synsets=(CHAIR,), models_per_synset=2)
    fx.make_shapenet_v1(tmp_path / "v1", synsets=(CHAIR,), models_per_synset=2, seed=1)
    mixed = tmp_path / "mixed"
    shutil.copytree(tmp_path / "v2", mixed)
    shutil.copytree(tmp_path / "v1" / CHAIR, mixed / CHAIR, dirs_exist_ok=True)
    refs = list_shapenet(mixed)
    assert sorted(r.get("version") for r in refs) == ["v1", "v1", "v2", "v2"]
    assert {r.get("version") for r in list_shapenet(mixed, version="v1")} == {"v1"}
    assert len(list_shapenet(mixed, version="v2")) == 2
    with pytest.raises(ValueError, match="version must be"):
        list_shapenet(mixed, version="v3")


def test_shapenet_textures_load_from_root(tmp_path):
    """The fixtures are real: the v2 MTL's ../images/texture0.jpg resolves from the model folder."""
    fx.make_shapenet_v2(tmp_path, synsets=(CHAIR,), models_per_synset=1)
    (ref,) = list_shapenet(tmp_path)
    mtl = (Path(ref.path).parent / "model_normalized.mtl").read_text()
    assert "map_Kd ../images/texture0.jpg" in mtl
    assert (Path(ref.root) / "images" / "texture0.jpg").is_file()
    resolver = trimesh.resolvers.FilePathResolver(ref.path, allow_anywhere=True)
    scene = trimesh.load(ref.path, resolver=resolver, process=False)
    images = [getattr(g.visual.material, "image", None) for g in scene.geometry.values()]
    assert sum(im is not None for im in images) == 1  # the textured material
    assert sum(len(g.faces) for g in scene.geometry.values()) == 12
    mesh = trimesh.load(ref.path, force="mesh")
    assert mesh.volume > 0  # outward winding


def test_shapenet_category_filter(tmp_path):
    info = fx.make_shapenet_v2(tmp_path)
    chairs = [k for k in info["keys"] if k.startswith(CHAIR)]
    assert [r.key for r in list_shapenet(tmp_path, ["chair"])] == chairs
    assert [r.key for r in list_shapenet(tmp_path, [CHAIR])] == chairs
    assert {r.synset for r in list_shapenet(tmp_path, ["aeroplane", "chair"])} == {CHAIR, PLANE}
    assert {r.synset for r in list_shapenet(tmp_path, ["gizmo"])} == {UNKNOWN}  # taxonomy word
    with pytest.raises(ValueError, match="unknown ShapeNet category 'spaceship'"):
        list_shapenet(tmp_path, ["spaceship"])
    skipped = []
    assert list_shapenet(tmp_path, ["lamp"], skipped=skipped) == []
    assert any("'lamp'" in reason for _, reason in skipped)


def test_shapenet_denylist(tmp_path, monkeypatch):
    info = fx.make_shapenet_v2(tmp_path)
    bad = info["keys"][:2]
    deny = tmp_path / "deny.txt"
    deny.write_text(f"# broken models\n{bad[0]}  # no faces\n\n{bad[1]}\n")
    assert sources.load_denylist(deny) == frozenset(bad)
    keys = [r.key for r in list_shapenet(tmp_path, denylist=deny)]
    assert keys == info["keys"][2:]
    assert [r.key for r in list_shapenet(tmp_path, denylist=[bad[0]])] == info["keys"][1:]
    # the built-in list is applied too
    monkeypatch.setattr(denylist, "BUILTIN_DENYLIST", frozenset({info["keys"][-1]}))
    assert [r.key for r in list_shapenet(tmp_path)] == info["keys"][:-1]


def test_shapenet_split_file_override(tmp_path):
    info = fx.make_shapenet_v2(tmp_path, synsets=(CHAIR,))
    k0, k1 = info["keys"][:2]
    csvf = tmp_path / "all.csv"
    lines = ["id,synsetId,subSynsetId,modelId,split"]
    for i, (k, s) in enumerate([(k0, "val"), (k1, "test")]):
        syn, mid = k.split("/")
        lines.append(f"{i},{int(syn)},{int(syn)},{mid},{s}")  # official CSV drops the leading zero
    csvf.write_text("\n".join(lines) + "\n")
    assert sources.load_split_file(csvf) == {k0: "val", k1: "test"}
    splits = {r.key: r.split for r in list_shapenet(tmp_path, split_overrides=csvf)}
    assert splits[k0] == "val" and splits[k1] == "test"
    assert splits[info["keys"][2]] == split_of(info["keys"][2])
    (tmp_path / "bad.csv").write_text("key,split\nx/y,holdout\n")
    with pytest.raises(ValueError, match=r"bad.csv, line 2: split must be one of"):
        sources.load_split_file(tmp_path / "bad.csv")


def test_shapenet_test_only_and_missing_root(tmp_path):
    fx.make_shapenet_v2(tmp_path)
    refs = list_shapenet(tmp_path, test_only=["airplane"])
    assert {r.split for r in refs if r.synset == PLANE} == {"test"}
    with pytest.raises(ValueError, match="is not a folder"):
        list_shapenet(tmp_path / "nope")


# ------------------------------------------------------------------- split


def _ids(n, seed=0):
    rng = random.Random(seed)
    return [f"{rng.getrandbits(128):032x}" for _ in range(n)]


def test_split_matches_documented_rule():
    for key in ["03001627/abc", "procedural/chair/3", "x/y.obj"]:
        u = int(hashlib.sha256(key.encode()).hexdigest()[:8], 16) / 2**32
        assert sources.split_value(key) == u
        assert split_of(key) == ("test" if u < 0.2 else "train")
        assert split_of(key, 0.2, 0.1) == ("test" if u < 0.2 else "val" if u < 0.3 else "train")


def test_split_fractions_on_many_ids():
    keys = [f"{CHAIR}/{m}" for m in _ids(2000)]
    splits = [split_of(k) for k in keys]
    assert abs(splits.count("test") / 2000 - 0.2) < 0.03
    assert set(splits) == {"train", "test"}
    s3 = [split_of(k, 0.2, 0.1) for k in keys]
    assert abs(s3.count("val") / 2000 - 0.1) < 0.03
    # val is carved from train: test models stay test
    assert all(b == "test" for a, b in zip(splits, s3) if a == "test")
    assert all(a == "train" for a, b in zip(splits, s3) if b == "val")
    with pytest.raises(ValueError, match="must be <= 1"):
        split_of("k", 0.8, 0.3)


def test_split_independent_of_order_and_other_models(tmp_path):
    ids = _ids(40, seed=1)
    a, b = tmp_path / "a", tmp_path / "b"
    for root, chosen in [(a, ids), (b, ids[::3])]:
        for m in chosen:
            d = root / CHAIR / m
            d.mkdir(parents=True)
            (d / "model.obj").write_text(fx.box_obj())
    full = {r.key: r.split for r in list_shapenet(a)}
    part = {r.key: r.split for r in list_shapenet(b)}
    assert set(part) < set(full)
    assert all(full[k] == s for k, s in part.items())
    shuffled = list(full)
    random.Random(3).shuffle(shuffled)
    assert {k: split_of(k) for k in shuffled} == full


# ------------------------------------------------------------------ folder


def test_list_folder(tmp_path):
    for rel in ["mugs/a.obj", "mugs/b.PLY", "cups/deep/c.glb", "cups/d.stl", "top.off",
                "mugs/readme.txt", ".hidden/e.obj", "mugs/.f.obj"]:
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("x")
    refs = list_folder(tmp_path)
    assert [r.key for r in refs] == ["cups/d.stl", "cups/deep/c.glb", "mugs/a.obj", "mugs/b.PLY", "top.off"]
    cats = {r.key: r.category for r in refs}
    assert cats["cups/deep/c.glb"] == "deep" and cats["mugs/b.PLY"] == "mugs"
    assert cats["top.off"] == tmp_path.name
    assert all(r.split == split_of(r.key) and Path(r.path).parent == Path(r.root) for r in refs)
    fixed = list_folder(tmp_path, extensions=["obj"], category="thing")
    assert [(r.key, r.category) for r in fixed] == [("mugs/a.obj", "thing")]
    assert [r.key for r in list_folder(tmp_path, categories=["mugs"], denylist=["mugs/a.obj"])] == ["mugs/b.PLY"]


# -------------------------------------------------------------- procedural


def test_list_procedural_keys_and_extra():
    refs = list_procedural(["chair", "airplane"], 5, seed=7)
    assert [r.key for r in refs[:5]] == [f"procedural/airplane/{i}" for i in range(5)]
    r = refs[-1]
    assert (r.category, r.path, r.root, r.synset) == ("chair", None, None, None)
    assert r.extra == (("category", "chair"), ("index", 4), ("seed", 7))
    assert refs == list_procedural(["airplane", "chair"], {"chair": 5, "airplane": 5}, seed=7)
    with pytest.raises(ValueError, match="no count for category 'chair'"):
        list_procedural(["chair"], {"table": 2}, seed=0)


@pytest.mark.parametrize("n", [2, 3, 5, 12, 50])
def test_procedural_has_train_and_test(n):
    cats = list(SHAPENET_SEEN)
    refs = list_procedural(cats, n, seed=0)
    for c in cats:
        splits = [r.split for r in refs if r.category == c]
        assert len(splits) == n
        assert "train" in splits and "test" in splits
        assert splits.count("test") == min(max(round(n * 0.2), 1), n - 1)
    # test models are the lowest-hash ones
    chair = [r for r in refs if r.category == "chair"]
    u_test = max(sources.split_value(r.key) for r in chair if r.split == "test")
    u_train = min(sources.split_value(r.key) for r in chair if r.split == "train")
    assert u_test < u_train


def test_procedural_val_and_test_only():
    refs = list_procedural(["chair", "bed"], 10, seed=0, val_fraction=0.2, test_only=["bed"])
    chair = [r.split for r in refs if r.category == "chair"]
    assert (chair.count("test"), chair.count("val"), chair.count("train")) == (2, 2, 6)
    assert {r.split for r in refs if r.category == "bed"} == {"test"}
    assert [r.split for r in list_procedural(["chair"], 1, seed=0)] == ["train"]


def test_procedural_split_models_grows_the_train_split_only():
    base = list_procedural(["chair", "lamp", "bed"], 20, seed=0, test_fraction=0.1, val_fraction=0.1,
                           test_only=["bed"])
    grown = list_procedural(["chair", "lamp", "bed"], 30, seed=0, test_fraction=0.1, val_fraction=0.1,
                            test_only=["bed"], split_models=20)
    first = {r.key: r.split for r in grown if int(r.key.rsplit("/", 1)[1]) < 20}
    assert first == {r.key: r.split for r in base if r.category != "bed"} | \
        {r.key: "test" for r in grown if r.category == "bed" and int(r.key.rsplit("/", 1)[1]) < 20}
    extra = [r for r in grown if r.category != "bed" and int(r.key.rsplit("/", 1)[1]) >= 20]
    assert len(extra) == 20 and {r.split for r in extra} == {"train"}
    assert {r.split for r in grown if r.category == "bed"} == {"test"}  # unseen: all test, however many
    for cat in ("chair", "lamp"):
        splits = [r.split for r in grown if r.category == cat]
        assert (splits.count("test"), splits.count("val"), splits.count("train")) == (2, 2, 26)
    with pytest.raises(ValueError, match="split_models must be an int >= 1"):
        list_procedural(["chair"], 5, seed=0, split_models=0)


def test_catalogue_split_models(tmp_path):
    defaults = yaml.safe_load(Path(catalogue._DEFAULT_CATALOGUE).read_text())["defaults"]
    for value, ok in ((4, True), (0, False), ("4", False)):
        p = tmp_path / f"cat{value}.yaml"
        p.write_text(yaml.safe_dump({"defaults": defaults, "datasets": {"m": {
            "description": "grown",
            "source": {"type": "procedural", "seed": 0, "per_category": 6, "split_models": value},
            "categories": {"seen": ["chair"]}, "splits": {"test_fraction": 0.25}}}}))
        if ok:
            refs = resolve_source(catalogue_entry("m", p))
            assert [r.split for r in refs if int(r.key.rsplit("/", 1)[1]) >= 4] == ["train", "train"]
            assert [r.split for r in refs].count("test") == 1
        else:
            with pytest.raises(ValueError, match="split_models must be an int >= 1"):
                resolve_source(catalogue_entry("m", p))


# ------------------------------------------------------------------- Pix3D


def test_list_pix3d_drops_truncated_and_occluded(tmp_path):
    info = fx.make_pix3d(tmp_path)
    refs = list_pix3d(tmp_path)
    assert [r.key for r in refs] == info["kept_strict"]  # slightly occluded dropped too, as the paper
    assert len(refs) < len(info["records"])
    assert all(not r.get("truncated") and not r.get("occluded") for r in refs)
    assert not any(r.get("slightly_occluded") for r in refs)
    loose = list_pix3d(tmp_path, drop_slightly_occluded=False)
    assert [r.key for r in loose] == info["kept"] and any(r.get("slightly_occluded") for r in loose)
    r = next(r for r in refs if r.category == "chair")
    assert r.split == "test" and r.get("seen") is True
    assert r.key == "pix3d/chair/IKEA_JULES_1/0001"
    assert r.get("model_key") == "pix3d/chair/IKEA_JULES_1"
    assert Path(r.path) == tmp_path / "model/chair/IKEA_JULES_1/model.obj"
    assert Path(r.get("image")).is_file() and Path(r.get("mask")).is_file()
    assert r.get("bbox") == (6, 4, 18, 12) and r.get("img_size") == (24, 16)
    assert next(r for r in refs if r.category == "bed").get("seen") is False


def test_pix3d_categories_and_missing_files(tmp_path):
    fx.make_pix3d(tmp_path)
    assert {r.category for r in list_pix3d(tmp_path, PIX3D_SEEN)} == {"chair", "sofa", "table"}
    assert {r.category for r in list_pix3d(tmp_path, ["desk"])} == {"desk"}
    with pytest.raises(ValueError, match="unknown Pix3D categories"):
        list_pix3d(tmp_path, ["airplane"])
    (tmp_path / "img/sofa/0001.png").unlink()
    skipped = []
    refs = list_pix3d(tmp_path, skipped=skipped)
    assert "sofa" not in {r.category for r in refs}
    assert len(skipped) == 1 and "missing files" in skipped[0][1]
    with pytest.raises(ValueError, match="pix3d.json: cannot read"):
        list_pix3d(tmp_path / "img")


# --------------------------------------------------------------- catalogue


def test_catalogue_loads_and_every_entry_validates():
    cat = load_catalogue()
    names = set(cat["datasets"])
    assert {"demo", "procedural", "shapenet13", "shapenet-chair", "shapenet-unseen", "pix3d"} <= names
    for name in names:
        e = catalogue_entry(name)
        sources.validate_entry(name, e)
        assert set(sources.RENDER_KEYS) <= set(e["render"])
        assert e["source"]["type"] in sources.SOURCE_TYPES
    demo = catalogue_entry("demo")
    assert demo["render"]["resolution"] == 64 and demo["render"]["views"] == 4
    full = catalogue_entry("procedural")
    assert full["categories"]["seen"] == list(SHAPENET_SEEN)
    assert full["categories"]["unseen"] == list(SHAPENET_UNSEEN)
    assert catalogue_entry("shapenet13")["categories"]["seen"] == list(SHAPENET_SEEN)
    with pytest.raises(CatalogueError, match="no dataset 'nope'"):
        catalogue_entry("nope")


def test_catalogue_refuses_python_tags(tmp_path):
    p = tmp_path / "evil.yaml"
    p.write_text("datasets:\n  x: !!python/object/apply:os.system ['echo hi']\n")
    with pytest.raises(CatalogueError, match=r"evil.yaml: only plain YAML") as exc:
        load_catalogue(p)
    assert "python/object" in str(exc.value)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda e: e.pop("description"), "missing field 'description'"),
        (lambda e: e["source"].update(type="zip"), "source.type must be one of"),
        (lambda e: e["categories"].update(seen=["chair", "dragon"]), "unknown procedural categories"),
        (lambda e: e["render"].update(views=0), r"render.views must be in 1\.\.64, got 0"),
        (lambda e: e["render"].update(resolution=4), r"render.resolution must be in 8\.\.2048, got 4"),
        (lambda e: e["render"].update(points="many"), "render.points must be an integer, got 'many'"),
        (lambda e: e["render"].pop("U"), "render.U is missing"),
        (lambda e: e["render"].update(elevation_range=[10, -10]), "render.elevation_range"),
        (lambda e: e["render"].update(colour="red"), "render.colour is not a render setting"),
        (lambda e: e["render"].update(gt={"votes": 9}), r"render.gt.votes must be in 0\.\.8, got 9"),
        (lambda e: e["render"].update(gt={"nonsense": 1}), "render.gt.nonsense is not a ground-truth setting"),
        (lambda e: e["render"].update(gt_method="exact"), "render.gt_method must be one of dense, paper, raycast"),
        (lambda e: e["render"].update(raycast_check="yes"), "render.raycast_check must be true or false"),
        (lambda e: e["splits"].update(rule="random"), "splits.rule"),
        (lambda e: e.update(strict_materials="yes"), "strict_materials must be true or false"),
        (lambda e: e["render"].update(sampler="sobol"), "render.sampler must be one of independent, stratified"),
        (lambda e: e["render"].update(sampler="stratified", spp=20), "render: spp 20 with the stratified sampler "
                                                                     "would render 25 samples per pixel"),
    ],
)
def test_catalogue_invalid_entries(tmp_path, edit, message):
    data = yaml.safe_load(Path(catalogue._DEFAULT_CATALOGUE).read_text())
    entry = data["datasets"]["demo"]
    entry["render"] = {**data["defaults"]["render"], **entry["render"]}
    entry["splits"] = dict(data["defaults"]["splits"])
    edit(entry)
    p = tmp_path / "cat.yaml"
    p.write_text(yaml.safe_dump({"datasets": {"demo": entry}}))
    with pytest.raises(CatalogueError, match=message) as exc:
        load_catalogue(p)
    assert "cat.yaml" in str(exc.value) and "'demo'" in str(exc.value)


def test_resolve_procedural_entries():
    demo = catalogue_entry("demo")
    refs = resolve_source(demo)
    summary = sources.summarise(refs)
    for c in demo["categories"]["seen"]:
        assert sum(summary[c].values()) == demo["source"]["per_category"]
        assert summary[c]["train"] > 0 and summary[c]["test"] > 0
    for c in demo["categories"]["unseen"]:
        assert summary[c] == {"train": 0, "val": 0, "test": demo["source"]["per_category_unseen"]}
    assert len({r.key for r in refs}) == len(refs)
    assert resolve_source(demo) == refs  # deterministic


def test_resolve_shapenet_and_pix3d_entries(tmp_path):
    info = fx.make_shapenet_v2(tmp_path / "sn", synsets=(CHAIR, "02818832"), models_per_synset=4)
    e = catalogue_entry("shapenet-chair")
    with pytest.raises(ValueError, match="needs its root folder"):
        resolve_source(e)
    refs = resolve_source(e, source_root=tmp_path / "sn")
    assert [r.key for r in refs] == [k for k in info["keys"] if k.startswith(CHAIR)]
    assert len(resolve_source({**e, "limit": 2}, source_root=tmp_path / "sn")) == 2
    deny = tmp_path / "deny.txt"
    deny.write_text(refs[0].key + "\n")
    e_deny = {**e, "source": {**e["source"], "denylist": str(deny)}}
    assert [r.key for r in resolve_source(e_deny, tmp_path / "sn")] == [r.key for r in refs[1:]]
    unseen = resolve_source(catalogue_entry("shapenet-unseen"), tmp_path / "sn")
    assert len(unseen) == 4 and {(r.category, r.split) for r in unseen} == {("bed", "test")}
    fx.make_pix3d(tmp_path / "p3d")
    p3d = resolve_source(catalogue_entry("pix3d"), tmp_path / "p3d")
    assert [r.key for r in p3d] == fx.make_pix3d(tmp_path / "p3d2")["kept_strict"]
    assert {r.split for r in p3d} == {"test"}


def test_apply_limit_is_stable_subset():
    refs = list_procedural(["chair", "table"], 20, seed=0)
    five = sources.apply_limit(refs, 5)
    assert sources.summarise(five)["chair"]["train"] + sources.summarise(five)["chair"]["test"] == 5
    assert sources.apply_limit(list(reversed(refs)), 5) == five[::-1]  # same subset, input order kept
    assert sources.apply_limit(refs, None) == refs
    per = sources.apply_limit(refs, {"chair": 3})
    assert len([r for r in per if r.category == "chair"]) == 3
    assert len([r for r in per if r.category == "table"]) == 20


@pytest.mark.parametrize("make", [fx.make_shapenet_v1, fx.make_shapenet_v2, fx.make_pix3d])
def test_fixture_models_load_with_their_textures(tmp_path, make):
    """Each listed ref loads through datagen.mesh with ref.root: 12 faces, one textured part."""
    mesh_mod = pytest.importorskip("datagen.mesh")
    make(tmp_path)
    refs = list_pix3d(tmp_path) if make is fx.make_pix3d else list_shapenet(tmp_path)
    for ref in refs[:3]:
        mesh = mesh_mod.load_mesh(ref.path, root=ref.root)
        assert mesh.n_faces == 12
        assert sum(p.texture is not None for p in mesh.parts) == 1


def test_procedural_entry_with_count_mapping(tmp_path):
    p = tmp_path / "cat.yaml"
    p.write_text(yaml.safe_dump({
        "defaults": yaml.safe_load(Path(catalogue._DEFAULT_CATALOGUE).read_text())["defaults"],
        "datasets": {"m": {
            "description": "mapping counts",
            "source": {"type": "procedural", "seed": 3, "per_category": {"chair": 4, "car": 2, "bed": 3}},
            "categories": {"seen": ["chair", "car"], "unseen": ["bed"]},
            "limit": {"chair": 3},
        }},
    }))
    refs = resolve_source(catalogue_entry("m", p))
    s = sources.summarise(refs)
    assert s == {"bed": {"train": 0, "val": 0, "test": 3},
                 "car": {"train": 1, "val": 0, "test": 1},
                 "chair": {"train": s["chair"]["train"], "val": 0, "test": s["chair"]["test"]}}
    assert sum(s["chair"].values()) == 3
    assert {r.get("seed") for r in refs} == {3}


# ------------------------------------------------------ one mesh file given on its own


@pytest.mark.parametrize("make, version", [(fx.make_shapenet_v2, "v2"), (fx.make_shapenet_v1, "v1")])
@pytest.mark.parametrize("with_taxonomy", [True, False])
def test_model_ref_for_file_is_the_listing_ref(tmp_path, make, version, with_taxonomy):
    """``datagen render <ShapeNet model file>`` gets the ref the build lists (root, key, category)."""
    make(tmp_path, with_taxonomy=with_taxonomy)
    listed = list_shapenet(tmp_path)
    assert len(listed) >= 6
    for ref in listed:
        assert ref.get("version") == version
        alone = sources.model_ref_for_file(ref.path)
        assert alone == dataclasses.replace(ref, split="test")
        assert alone.root == str(Path(ref.path).parent.parent if version == "v2" else Path(ref.path).parent)
    chair = next(r for r in listed if r.synset == "03001627")
    assert sources.model_ref_for_file(chair.path).category == "chair"
    odd = next(r for r in listed if r.synset == fx.UNKNOWN_SYNSET)
    # the unknown synset: its taxonomy name, else its id
    assert sources.model_ref_for_file(odd.path).category == ("widget" if with_taxonomy else fx.UNKNOWN_SYNSET)


def test_model_ref_for_file_other_layouts_and_root(tmp_path):
    f = tmp_path / "things" / "lamp" / "a.obj"
    f.parent.mkdir(parents=True)
    f.write_text("v 0 0 0\n")
    ref = sources.model_ref_for_file(f)
    assert (ref.key, ref.category, ref.root, ref.synset) == ("a.obj", "lamp", str(f.parent), None)
    # a models/model_normalized.obj whose grandparent is not a synset id is no ShapeNet model
    g = tmp_path / "x" / "y" / "models" / "model_normalized.obj"
    g.parent.mkdir(parents=True)
    g.write_text("v 0 0 0\n")
    assert sources.shapenet_model_dir(g) is None
    assert sources.model_ref_for_file(g).root == str(g.parent)
    ref = sources.model_ref_for_file(f, root=tmp_path / "things")
    assert (ref.key, ref.category, ref.root) == ("lamp/a.obj", "lamp", str(tmp_path / "things"))
    assert sources.model_ref_for_file(f, root=f.parent).category == "lamp"
    with pytest.raises(ValueError, match="not inside --root"):
        sources.model_ref_for_file(f, root=tmp_path / "x")
    with pytest.raises(ValueError, match="not a folder"):
        sources.model_ref_for_file(f, root=tmp_path / "nope")
