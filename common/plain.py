"""Python, numpy and torch values as plain data (dict, list, str, int, float, bool, None).

One converter for the files that hold metadata: checkpoint meta (JSON, strict, tuples
tagged so they round-trip), stage-2 manifests (YAML, anything unknown written as its
text) and evaluation reports (JSON without NaN: non-finite figures become null).
"""

from __future__ import annotations

import math

import numpy as np

#: Key of the one-entry dict that stands for a tuple with ``tuples="tag"``.
TUPLE_TAG = "__tuple__"


def to_plain(obj, *, unknown: str = "raise", tuples: str = "list", non_finite: str = "keep",
             where: str = "value"):
    """``obj`` as plain data.

    numpy scalars and 0-d arrays / tensors become Python numbers; dicts, lists and
    tuples are converted item by item.

    Args:
        unknown: what happens to a value of another type: ``"raise"`` (TypeError naming
            ``where`` and the key path; dict keys must then be str), ``"str"`` (its
            ``str()``) or ``"keep"`` (left as it is). Outside ``"raise"`` keys become str.
        tuples: ``"list"`` or ``"tag"`` (``{"__tuple__": [...]}``, undone by :func:`untag_tuples`).
        non_finite: floats that are NaN or infinite: ``"keep"`` or ``"none"`` (None).
        where: name of ``obj`` in error messages.
    """
    def conv(x, at):
        if x is None or isinstance(x, (bool, str)):
            return x
        if isinstance(x, np.bool_):
            return bool(x)
        if isinstance(x, (int, np.integer)):
            return int(x)
        if isinstance(x, (float, np.floating)):
            x = float(x)
            return None if non_finite == "none" and not math.isfinite(x) else x
        if isinstance(x, np.generic):
            return conv(x.item(), at)
        if isinstance(x, tuple):
            items = [conv(v, at) for v in x]
            return {TUPLE_TAG: items} if tuples == "tag" else items
        if isinstance(x, list):
            return [conv(v, at) for v in x]
        if isinstance(x, dict):
            out = {}
            for k, v in x.items():
                if not isinstance(k, str):
                    if unknown == "raise":
                        raise TypeError(f"{at}: dict keys must be str, got {k!r}")
                    k = str(k)
                out[k] = conv(v, f"{at}.{k}")
            return out
        if getattr(x, "ndim", None) == 0 and callable(getattr(x, "item", None)):  # 0-d array or tensor
            return conv(x.item(), at)
        if unknown == "str":
            return str(x)
        if unknown == "keep":
            return x
        raise TypeError(f"{at}: {type(x).__name__} is not plain JSON data")

    for name, value, allowed in (("unknown", unknown, ("raise", "str", "keep")), ("tuples", tuples, ("list", "tag")),
                                 ("non_finite", non_finite, ("keep", "none"))):
        if value not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return conv(obj, where)


def untag_tuples(obj):
    """The inverse of ``to_plain(..., tuples="tag")``: ``{"__tuple__": [...]}`` back to tuples."""
    if isinstance(obj, list):
        return [untag_tuples(v) for v in obj]
    if isinstance(obj, dict):
        if set(obj) == {TUPLE_TAG}:
            return tuple(untag_tuples(v) for v in obj[TUPLE_TAG])
        return {k: untag_tuples(v) for k, v in obj.items()}
    return obj
