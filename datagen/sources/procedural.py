"""References to the built-in procedural shapes (``datagen.procedural.make_shape(category,
index, seed)``); only references are listed here: :func:`list_procedural`."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping

from .denylist import resolve_denylist
from .refs import ModelRef, SourceError, make_extra
from .splits import DEFAULT_TEST_FRACTION, DEFAULT_VAL_FRACTION, _check_fractions, _rank_splits

def list_procedural(
    categories: Iterable[str],
    per_category: int | Mapping[str, int],
    seed: int,
    *,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = DEFAULT_VAL_FRACTION,
    test_only: Iterable[str] = (),
    denylist: Iterable[str] | str | os.PathLike | None = None,
    split_models: int | None = None,
) -> list[ModelRef]:
    """References to procedural shapes ``make_shape(category, index, seed)``.

    Args:
        categories: category names (the procedural library's, e.g. :data:`PAPER_CATEGORIES`).
        per_category: models per category, one int for all or ``{category: n}``
            (a category missing from the mapping is an error).
        seed: the library seed, stored in ``extra``.
        test_fraction, val_fraction: split by hash rank within each category
            (:mod:`.splits`): at least one train and one test model per
            category when it has two or more.
        test_only: categories whose models are all ``test`` (unseen categories).
        denylist: keys to skip.
        split_models: split only the first ``split_models`` models of a category by rank; the
            models from index ``split_models`` on are ``train``. So a set grows by training
            models while its val and test models stay those of ``split_models`` models.

    Returns:
        ModelRefs sorted by (category, index), ``key = "procedural/<category>/<index>"``,
        ``path = root = None``, ``extra = (("category", c), ("index", i), ("seed", seed))``.
    """
    if isinstance(categories, str):
        categories = [categories]
    categories = list(dict.fromkeys(categories))
    _check_fractions(test_fraction, val_fraction)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise SourceError(f"seed must be an int, got {seed!r}")
    if split_models is not None and (isinstance(split_models, bool) or not isinstance(split_models, int)
                                     or split_models < 1):
        raise SourceError(f"split_models must be an int >= 1, got {split_models!r}")
    test_cats = set(test_only)
    deny = resolve_denylist(denylist)
    refs = []
    for cat in sorted(categories):
        if isinstance(per_category, Mapping):
            if cat not in per_category:
                raise SourceError(f"per_category has no count for category {cat!r}")
            n = per_category[cat]
        else:
            n = per_category
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise SourceError(f"per_category[{cat!r}] must be a non-negative int, got {n!r}")
        keys = [f"procedural/{cat}/{i}" for i in range(n)]
        pool = n if split_models is None else min(n, split_models)
        splits = ["test"] * n if cat in test_cats else \
            _rank_splits(keys[:pool], test_fraction, val_fraction) + ["train"] * (n - pool)
        for i, (key, split) in enumerate(zip(keys, splits)):
            if key in deny:
                continue
            refs.append(ModelRef(key=key, category=cat, split=split,
                                 extra=make_extra(category=cat, index=i, seed=seed)))
    return refs


def _check_procedural_names(categories: list[str], name: str) -> None:
    """If the procedural library is importable, check that it knows every category."""
    try:
        from datagen import procedural  # noqa: PLC0415 (optional module)
    except ImportError:
        return
    known = getattr(procedural, "CATEGORIES", None)
    if known is None:
        return
    unknown = [c for c in categories if c not in known]
    if unknown:
        raise SourceError(f"dataset {name!r}: procedural library has no categories {unknown}; it has {list(known)}")
