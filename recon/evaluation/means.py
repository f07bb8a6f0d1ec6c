"""The mean rows of the tables, each of the kind the paper prints: :func:`table_mean`, the one
aggregation of per-category figures that the evaluation (:func:`recon.evaluation.report.aggregate`),
the comparison with the paper (:mod:`pipelines.comparison`) and the test that recomputes the
paper's own mean rows all use.

Kinds (:data:`MEAN_KINDS`):

* ``models``: the mean over test models, each category weighted by its number of models (the
  paper's ShapeNet seen tables, weighted by the 3D-R2N2 test split's counts,
  :data:`R2N2_TEST_COUNTS`; on other data by the models evaluated);
* ``categories``: each category weighs the same (the paper's ShapeNet unseen table);
* ``images``: the mean over test images, each category weighted by its number of images
  (the paper's Pix3D mean-seen and mean-unseen rows).

:func:`mean_kind` says which kind a group of an evaluation prints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

#: the kinds of mean and their labels in the tables
MEAN_LABELS = {"models": "mean over models", "categories": "mean over categories", "images": "mean over images"}
MEAN_KINDS = tuple(MEAN_LABELS)

#: test models per category of the 3D-R2N2 split of ShapeNetCore (the paper's 13 seen categories)
R2N2_TEST_COUNTS = {"airplane": 809, "bench": 364, "cabinet": 315, "car": 1500, "chair": 1356, "display": 219,
                    "lamp": 464, "loudspeaker": 324, "rifle": 475, "sofa": 635, "table": 1702, "telephone": 211,
                    "vessel": 388}

def _finite(x) -> bool:
    return x is not None and not isinstance(x, bool) and math.isfinite(x)


def table_mean(values: Mapping[str, float | None], mean: str, counts: Mapping[str, float] | None = None):
    """The mean row of one column: ``values`` (category -> figure, None or nan where there is none)
    averaged as ``mean`` says (one of :data:`MEAN_KINDS`).

    ``categories``: the plain mean of the figures. ``models`` / ``images``: each figure weighted by
    its category's count in ``counts`` (category -> models or images; required), i.e. the mean over
    the models (images) of the categories that have a figure. Returns None when no category has a
    figure (or all of them weigh 0)."""
    if mean not in MEAN_LABELS:
        raise ValueError(f"mean must be one of {MEAN_KINDS}, got {mean!r}")
    cats = [c for c, v in values.items() if _finite(v)]
    if mean == "categories":
        weights = {c: 1.0 for c in cats}
    else:
        if counts is None:
            raise ValueError(f"a mean over {mean} needs the counts of each category")
        missing = [c for c in cats if c not in counts]
        if missing:
            raise ValueError(f"no count for categories {missing}")
        weights = {c: float(counts[c]) for c in cats}
    total = sum(weights.values())
    if not cats or total <= 0:
        return None
    return sum(weights[c] * float(values[c]) for c in cats) / total


def mean_kind(group: str, source_type: str | None) -> str:
    """The kind of mean the paper prints for ``group`` (seen / unseen / other) of a build of
    ``source_type``: over images on Pix3D, over categories for unseen ShapeNet categories, else
    over models."""
    if source_type == "pix3d":
        return "images"
    return "categories" if group == "unseen" else "models"


def r2n2_weights(categories, source_type: str | None, split: str | None) -> dict | None:
    """:data:`R2N2_TEST_COUNTS` when the data is ShapeNet's test split of the paper's seen categories
    (every category one of the 13), else None (weights: the models evaluated)."""
    cats = set(categories)
    if source_type == "shapenet" and split == "test" and cats and cats <= set(R2N2_TEST_COUNTS):
        return {c: R2N2_TEST_COUNTS[c] for c in cats}
    return None


def other_kind(kind: str) -> str:
    """The mean printed beside ``kind``'s: over categories beside a mean over models or images,
    over models beside one over categories."""
    return "models" if kind == "categories" else "categories"


def mean_label(kind: str | None, head: str = "mean") -> str:
    """A mean row's name in the tables: ``mean over models`` (``head`` in place of "mean", e.g.
    ``mean-seen over images``); ``head`` alone for a report without a kind (an older one)."""
    return MEAN_LABELS[kind].replace("mean", head, 1) if kind in MEAN_LABELS else head
