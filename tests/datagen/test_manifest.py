"""The manifest as one typed model: what is written is exactly the writer's data, unknown keys
are kept, a malformed manifest is one line naming the file and the field, and folders of
schema 1 are refused in one line naming the command that rebuilds them."""

from __future__ import annotations

import pytest
import yaml

from datagen import shards
from datagen.shards.verify import verify
from tests.shardfixtures import as_schema_1, make_fake_build


@pytest.fixture
def fake(tmp_path):
    return make_fake_build(tmp_path / "fake", n_models=4, views=2, res=16)


def _edit(folder, fn):
    m = yaml.safe_load((folder / shards.MANIFEST).read_text())
    fn(m)
    (folder / shards.MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))


def test_the_dump_is_the_writers_data_in_its_order(fake):
    text = (fake / shards.MANIFEST).read_text()
    m = shards.read_manifest(fake)
    assert isinstance(m, shards.ModelManifest)
    assert yaml.safe_dump(m.plain(), sort_keys=False, allow_unicode=True) == text
    assert text.startswith(f"schema_version: {shards.SCHEMA_VERSION}\n") and shards.SCHEMA_VERSION == 2
    shards.write_manifest(fake, m)
    assert (fake / shards.MANIFEST).read_text() == text
    assert m.shards[0].rows == m["shards"][0]["rows"] == 2 and m.complete is True


def test_unknown_keys_are_kept_in_their_place(fake):
    def add(m):
        items = list(m.items())
        m.clear()
        m.update(items[:2] + [("note", {"by": "hand"})] + items[2:])
        m["shards"][0]["checked"] = True

    _edit(fake, add)
    text = (fake / shards.MANIFEST).read_text()
    m = shards.read_manifest(fake)
    assert list(m.plain())[2] == "note" and m["note"] == {"by": "hand"} and m.shards[0].checked is True
    shards.write_manifest(fake, m)
    assert (fake / shards.MANIFEST).read_text() == text
    assert verify(fake) == []


@pytest.mark.parametrize("change, field", [
    (lambda m: m["shards"][0].__setitem__("rows", "two"), "field shards[0].rows: Input should be a valid integer"),
    (lambda m: m.pop("shards"), "field shards: Field required"),
    (lambda m: m.__setitem__("complete", "yes"), "field complete: Input should be a valid boolean"),
    (lambda m: m["failures"].append({"key": "a/b"}), "field failures[0].reason: Field required"),
    (lambda m: m["shards"].append("shard-00002.h5"), "field shards[2]: Input should be a valid dictionary"),
    (lambda m: m.__setitem__("schema_version", "2"), "field schema_version: Input should be a valid integer"),
])
def test_a_malformed_manifest_is_one_line_naming_file_and_field(fake, change, field):
    _edit(fake, change)
    with pytest.raises(shards.ShardError) as e:
        shards.read_manifest(fake)
    msg = str(e.value)
    assert msg.startswith(f"{fake / shards.MANIFEST}: {field}") and "\n" not in msg, msg
    assert verify(fake) == [msg]


def test_a_malformed_stage2_manifest_names_the_field(tmp_path):
    (tmp_path / shards.MANIFEST).write_text("schema_version: 2\nkind: stage2\nrows: {train: many}\nshards: []\n")
    with pytest.raises(shards.ShardError, match=r"field rows\.train: Input should be a valid integer \(got 'many'\)"):
        shards.read_manifest(tmp_path)


def test_a_writer_cannot_write_a_malformed_manifest(tmp_path):
    with pytest.raises(shards.ShardError, match="field shards: Field required"):
        shards.write_manifest(tmp_path, {"schema_version": shards.SCHEMA_VERSION})
    assert not (tmp_path / shards.MANIFEST).exists()


def test_a_schema_1_build_is_refused_in_one_line(fake):
    from recon.data.datasets import ModelRows

    as_schema_1(fake)
    with pytest.raises(shards.ShardError) as e:
        shards.read_manifest(fake)
    msg = str(e.value)
    assert msg == (f"{fake / shards.MANIFEST}: schema_version 1 is no longer read (this version reads 2); "
                   "rebuild the folder: "
                   "python -m datagen build fake --out NEW_FOLDER")
    assert verify(fake) == [msg]
    with pytest.raises(shards.ShardError, match="schema_version 1"):
        ModelRows(fake)


def test_a_schema_1_render_and_stage2_folder_name_their_commands(tmp_path):
    render = tmp_path / "render"
    render.mkdir()
    (render / shards.MANIFEST).write_text(
        "schema_version: 1\nname: render\nsource: {type: model, spec: procedural/chair/0}\nshards: []\n")
    with pytest.raises(shards.ShardError, match=f"python -m datagen render procedural/chair/0 --out {render} --force$"):
        shards.read_manifest(render)
    s2 = tmp_path / "s2"
    s2.mkdir()
    (s2 / shards.MANIFEST).write_text(yaml.safe_dump({
        "schema_version": 2, "stage2_schema_version": 1, "kind": "stage2",
        "source": {"data": "/d/data", "good_run": "/d/runs/good", "bad_run": "/d/runs/bad"}, "shards": []}))
    with pytest.raises(shards.ShardError) as e:
        shards.read_manifest(s2)
    assert str(e.value).endswith(f"python -m recon stage2 --data /d/data --good /d/runs/good --bad /d/runs/bad "
                                 f"--out {s2}")


def test_a_newer_schema_is_refused(fake):
    _edit(fake, lambda m: m.__setitem__("schema_version", 3))
    with pytest.raises(shards.ShardError, match="schema_version 3 is newer than this package reads"):
        shards.read_manifest(fake)


def test_a_resumed_build_refuses_a_schema_1_folder(fake, tmp_path):
    """A build into a folder of schema 1 never keeps its shards: it is refused, naming the rebuild."""
    from datagen.build.resume import previous_shards

    as_schema_1(fake)
    with pytest.raises(shards.ShardError, match="rebuild the folder: python -m datagen build fake"):
        previous_shards(fake, plan=None)


def test_a_writers_data_is_written_as_yaml_writes_it(tmp_path):
    """The same text as ``yaml.safe_dump`` of the writer's dict: its order, and a list two keys
    share written once with an alias (a build's ``elevation_range``)."""
    shared = [-30.0, 60.0]
    data = {"schema_version": shards.SCHEMA_VERSION, "name": "x", "extra": {"b": 1, "a": 2},
            "config": {"render": {"elevation_range": shared}, "seed": 0},
            "conventions": {"input_views": {"elevation_range": shared}},
            "shards": [{"file": "shard-00000.h5", "rows": 0, "sha256": "0" * 64, "bytes": 0}]}
    shards.write_manifest(tmp_path, shards.ModelManifest.model_validate(data))
    text = (tmp_path / shards.MANIFEST).read_text()
    assert text == yaml.safe_dump(data, sort_keys=False, allow_unicode=True) and "&id001" in text
