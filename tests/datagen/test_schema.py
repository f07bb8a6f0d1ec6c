"""The one shard schema (datagen/shards/schema.py) against DESIGN.md's tables and against what the
writer, verify and the readers do with it."""

from __future__ import annotations

import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from datagen.shards import schema
from datagen.shards.schema import MODEL_COLUMNS, STAGE2_SCHEMA

DESIGN = Path(__file__).resolve().parents[2] / "docs" / "DESIGN.md"
#: DESIGN.md's section holding each group's table
SECTIONS = {"model": "## Shards", "extra": "### Extra shard datasets", "photo": "Extra datasets of a photo row",
            "stage2": "### Stage-2 folders"}


def _table_after(heading: str) -> list[tuple[str, str, str, str]]:
    text = DESIGN.read_text(encoding="utf-8")
    start = text.index(heading)
    rows, seen = [], False
    for line in text[start:].splitlines()[1:]:
        if line.startswith("| name | shape | dtype | meaning |"):
            seen = True
            continue
        if seen and line.startswith("|---"):
            continue
        if seen and not line.startswith("|"):
            break
        if seen:
            cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
            rows.append((cells[0].strip("`"), cells[1], cells[2], cells[3]))
    return rows


@pytest.mark.parametrize("group", sorted(SECTIONS))
def test_design_tables_are_the_schema(group):
    columns = STAGE2_SCHEMA if group == "stage2" else MODEL_COLUMNS
    want = [(c.name, c.shape_text, c.dtype, c.meaning) for c in columns.values() if c.group == group]
    got = _table_after(SECTIONS[group])
    assert got == want, f"DESIGN.md's table under {SECTIONS[group]!r} and schema.py's {group} columns differ"


def test_every_column_in_one_group_and_required_ones_are_the_model_group():
    for c in [*MODEL_COLUMNS.values(), *STAGE2_SCHEMA.values()]:
        assert c.group in SECTIONS
        assert c.required == (c.group in ("model", "stage2")), c.name
        assert c.dtype == "str" or np.dtype(c.dtype), c.name
        assert c.dims[0] == "N"


def test_required_tables_derive_from_the_columns():
    assert schema.REQUIRED == {c.name: (c.dtype, c.ndim) for c in MODEL_COLUMNS.values() if c.required}
    assert set(schema.STAGE2_REQUIRED) == set(STAGE2_SCHEMA)


def test_empty_shapes_follow_the_named_dimensions():
    shapes = schema.empty_shapes(MODEL_COLUMNS, {"Vi": 4, "H": 64, "W": 64, "P": 100})
    assert shapes["rgb"] == ((4, 64, 64, 3), np.uint8)
    assert shapes["view_depth"] == ((8, 64, 64), np.float32)
    assert shapes["points"] == ((100, 6), np.float32)
    assert shapes["silhouette_iou"] == ((), np.float32)
    assert shapes["degraded"] == ((), str)
    assert "key" not in shapes


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A one-model dataset made by ``python -m datagen render`` (the writer of every build)."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("schema") / "one"
    subprocess.run([sys.executable, "-m", "datagen", "render", "procedural/chair/0", "--out", str(out),
                    "--res", "32", "--views", "2", "--spp", "4", "--points", "500"], check=True,
                   capture_output=True)
    return out


def test_a_built_shard_holds_the_schema(rendered):
    """Every dataset of a built shard is a column of the schema, with its dtype, its number of
    dimensions and the chunks the schema says."""
    shard = sorted(Path(rendered).glob("shard-*.h5"))[0]
    with h5py.File(shard, "r") as f:
        for name, ds in f.items():
            col = MODEL_COLUMNS[name]
            assert ds.ndim == col.ndim, name
            if col.dtype == "str":
                assert h5py.check_string_dtype(ds.dtype), name
            else:
                assert ds.dtype == np.dtype(col.dtype), name
            expect = {"row, view": (1, 1) + ds.shape[2:], "row": (1,) + ds.shape[1:], "whole": None}[col.chunking]
            assert ds.chunks == expect, (name, ds.chunks, col.chunking)
        for name in schema.REQUIRED:
            assert name in f, name
