"""common.plain: the one converter to plain data, under each of its rules."""

import json
import math

import numpy as np
import pytest
import torch

from common.plain import to_plain, untag_tuples
from common.tables import markdown_table

VALUE = {"a": (1, np.int64(2)), "f": np.float32(0.5), "nan": float("nan"), "b": np.bool_(True),
         "t": torch.tensor(3.0), "s": np.str_("x"), "l": [np.float64(1.5), None]}


def test_strict_tags_tuples_and_refuses_the_unknown():
    out = to_plain(VALUE, tuples="tag", where="meta")
    assert out["a"] == {"__tuple__": [1, 2]} and type(out["a"]["__tuple__"][1]) is int
    assert type(out["f"]) is float and out["f"] == 0.5 and math.isnan(out["nan"])
    assert out["b"] is True and out["t"] == 3.0 and out["l"] == [1.5, None]
    assert untag_tuples(json.loads(json.dumps(out)))["a"] == (1, 2)
    with pytest.raises(TypeError, match=r"meta\.x: ndarray is not plain JSON data"):
        to_plain({"x": np.zeros(2)}, where="meta")
    with pytest.raises(TypeError, match="dict keys must be str"):
        to_plain({1: 2})


def test_lenient_rules():
    assert to_plain(VALUE, unknown="keep", non_finite="none")["nan"] is None
    assert to_plain(VALUE)["a"] == [1, 2]
    arr = np.zeros(2)
    assert to_plain({1: arr}, unknown="keep")["1"] is arr
    assert to_plain({"x": arr, 2: object}, unknown="str") == {"x": str(arr), "2": str(object)}
    with pytest.raises(ValueError, match="unknown must be one of"):
        to_plain(1, unknown="drop")


def test_markdown_table():
    assert markdown_table(["a", "b"], [[1, "x"], ["–", 2.5]]) == [
        "| a | b |", "|---|---|", "| 1 | x |", "| – | 2.5 |", ""]
