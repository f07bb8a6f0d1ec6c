"""Which split a model is in: the split rule (the same everywhere; ``data_manifest.yaml`` repeats it).

Each model has a number ``u`` in [0, 1) computed from its key alone::

    u = int(sha256(key.encode("utf-8")).hexdigest()[:8], 16) / 2**32

where ``key`` is ``"<synset>/<model_id>"`` for ShapeNet, the relative path
for a folder and ``"procedural/<category>/<index>"`` for procedural shapes.
A model is ``test`` iff ``u < test_fraction`` (default 0.2, the paper's
80/20 split), ``val`` iff ``test_fraction <= u < test_fraction +
val_fraction`` (default ``val_fraction`` 0, so val is carved from train),
and ``train`` otherwise. The split of a model therefore depends only on its
own key: not on listing order, not on which other models exist, not on the
machine. An explicit override (:func:`load_split_file`, e.g. ShapeNet's
official ``all.csv`` with columns ``id, synsetId, subSynsetId, modelId,
split``) wins over the rule for the keys it names.

Procedural categories are small and of fixed size, so there the split is
chosen by rank instead: within a category of ``n`` models, the models are
ordered by ``u`` (ties by index); the first ``n_test = round(n *
test_fraction)`` are test, the next ``n_val = round(n * val_fraction)`` are
val, the rest train, with ``n_test`` clamped to [1, n - 1] when ``n >= 2`` so
that every category has at least one train and one test model (``n_val`` is
then reduced if it would leave no train model). Categories named in
``test_only`` (unseen categories) are all test.
"""

from __future__ import annotations

import csv
import hashlib
import os
from collections.abc import Mapping
from pathlib import Path

from .refs import SPLITS, SourceError

#: Default fraction of each category that goes to the test split (paper: 80/20).
DEFAULT_TEST_FRACTION = 0.2
#: Default fraction that goes to val (carved from train).
DEFAULT_VAL_FRACTION = 0.0


def split_value(key: str) -> float:
    """The split number ``u`` in [0, 1) of a key: ``int(sha256(key)[:8 hex], 16) / 2**32``."""
    digest = hashlib.sha256(key.encode("utf-8", "surrogateescape")).hexdigest()
    return int(digest[:8], 16) / 2**32


def _check_fractions(test_fraction: float, val_fraction: float) -> None:
    if not (0.0 <= test_fraction <= 1.0) or not (0.0 <= val_fraction <= 1.0):
        raise SourceError(
            f"test_fraction and val_fraction must lie in [0, 1], got {test_fraction}, {val_fraction}"
        )
    if test_fraction + val_fraction > 1.0:
        raise SourceError(f"test_fraction + val_fraction must be <= 1, got {test_fraction + val_fraction}")


def split_of(
    key: str,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = DEFAULT_VAL_FRACTION,
) -> str:
    """Split of one model by the hash rule (module docstring): depends on ``key`` alone."""
    _check_fractions(test_fraction, val_fraction)
    u = split_value(key)
    if u < test_fraction:
        return "test"
    if u < test_fraction + val_fraction:
        return "val"
    return "train"


def listed_split(key: str, category: str, overrides: Mapping[str, str], test_categories,
                 test_fraction: float, val_fraction: float) -> str:
    """The split a source lists a model in: an override for its key, else ``test`` for a
    test-only category, else the hash rule (:func:`split_of`)."""
    if key in overrides:
        return overrides[key]
    if category in test_categories:
        return "test"
    return split_of(key, test_fraction, val_fraction)


def load_split_file(path: str | os.PathLike) -> dict[str, str]:
    """Split overrides from a CSV file: ``{key: split}``.

    Accepted headers: ShapeNet's official split (``id, synsetId, subSynsetId,
    modelId, split``; ``synsetId`` may have lost its leading zero, as in the
    published ``all.csv``), or ``key, split``. Split values must be train, val
    or test.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise SourceError(f"split file {path}: cannot read ({exc})") from None
    out: dict[str, str] = {}
    for i, row in enumerate(rows, start=2):
        row = {(k or "").strip(): (v or "").strip() for k, v in row.items()}
        if "key" in row and row["key"]:
            key = row["key"]
        elif row.get("synsetId") and row.get("modelId"):
            key = f"{row['synsetId'].zfill(8)}/{row['modelId']}"
        else:
            raise SourceError(f"split file {path}, line {i}: needs columns 'key' or 'synsetId' and 'modelId'")
        split = row.get("split", "")
        if split not in SPLITS:
            raise SourceError(f"split file {path}, line {i}: split must be one of {SPLITS}, got {split!r}")
        out[key] = split
    return out


def _overrides(split_overrides: Mapping[str, str] | str | os.PathLike | None) -> dict[str, str]:
    if split_overrides is None:
        return {}
    if isinstance(split_overrides, (str, os.PathLike)):
        return load_split_file(split_overrides)
    bad = {k: v for k, v in split_overrides.items() if v not in SPLITS}
    if bad:
        raise SourceError(f"split_overrides: splits must be one of {SPLITS}, got {bad}")
    return dict(split_overrides)


def _rank_splits(keys: list[str], test_fraction: float, val_fraction: float) -> list[str]:
    n = len(keys)
    if n == 0:
        return []
    n_test = int(round(n * test_fraction))
    n_val = int(round(n * val_fraction))
    if n >= 2:
        n_test = min(max(n_test, 1), n - 1)
    n_val = max(0, min(n_val, n - n_test - (1 if n >= 2 else 0)))
    order = sorted(range(n), key=lambda i: (split_value(keys[i]), i))
    out = ["train"] * n
    for rank, i in enumerate(order):
        if rank < n_test:
            out[i] = "test"
        elif rank < n_test + n_val:
            out[i] = "val"
    return out
