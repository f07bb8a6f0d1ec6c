"""Folders of meshes (obj, ply, off, glb, gltf, stl), the category taken from each file's parent
folder or fixed: :func:`list_folder`; and one mesh file given on its own (ShapeNetCore and
ModelNet layouts recognised): :func:`model_ref_for_file`."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from .denylist import resolve_denylist
from .refs import ModelRef, SourceError
from .shapenet import _shapenet_ref, read_taxonomy, shapenet_model_dir, synset_name
from .splits import DEFAULT_TEST_FRACTION, DEFAULT_VAL_FRACTION, _check_fractions, _overrides, listed_split

#: Mesh file extensions a folder source picks up (lower case, no dot).
MESH_EXTENSIONS = ("obj", "ply", "off", "glb", "gltf", "stl")


def model_ref_for_file(path: str | os.PathLike, root: str | os.PathLike | None = None,
                       split: str = "test") -> ModelRef:
    """The ref of one mesh file given on its own (``datagen render``), by the build's rules.

    * ``root`` given: the model may read from ``root`` (which must hold the file),
      key = the path relative to it, category = the file's folder name (``root``'s
      own name for a file directly in it), as for a folder source.
    * a ShapeNetCore v1 / v2 model file (:func:`shapenet_model_dir`): root the model
      folder, key ``<synset>/<id>``, category the synset's name (``taxonomy.json`` of
      the ShapeNet root if present, else the built-in table), as :func:`list_shapenet`.
    * a ModelNet file (``<category>/train|test/<category>_NNNN.off``): root the file's
      folder, key ``<category>/<file name>``, category the folder above ``train``/``test``,
      split that folder's name.
    * otherwise: root the file's folder, key the file name, category the folder's name.
    """
    p = Path(os.path.abspath(path))
    if root is not None:
        r = Path(os.path.abspath(root))
        if not r.is_dir():
            raise SourceError(f"--root {r}: not a folder")
        try:
            rel = p.relative_to(r)
        except ValueError:
            raise SourceError(f"{p}: not inside --root {r}") from None
        cat = p.parent.name if p.parent != r else r.name
        return ModelRef(key=rel.as_posix(), category=cat or "model", split=split, path=str(p), root=str(r))
    found = shapenet_model_dir(p)
    if found is not None:
        model_dir, ver = found
        tax_file = model_dir.parent.parent / "taxonomy.json"
        taxonomy = read_taxonomy(tax_file) if tax_file.is_file() else None
        return _shapenet_ref(model_dir, p, ver, synset_name(model_dir.parent.name, taxonomy), split)
    if p.parent.name in ("train", "test") and p.suffix.lower() == ".off" and p.name.startswith(p.parent.parent.name + "_"):
        cat = p.parent.parent.name
        return ModelRef(key=f"{cat}/{p.name}", category=cat, split=p.parent.name, path=str(p), root=str(p.parent))
    return ModelRef(key=p.name, category=p.parent.name or "model", split=split, path=str(p), root=str(p.parent))


def list_folder(
    root: str | os.PathLike,
    extensions: Iterable[str] = MESH_EXTENSIONS,
    category: str | None = None,
    *,
    categories: Iterable[str] | str | None = None,
    denylist: Iterable[str] | str | os.PathLike | None = None,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = DEFAULT_VAL_FRACTION,
    split_overrides: Mapping[str, str] | str | os.PathLike | None = None,
    test_only: Iterable[str] = (),
) -> list[ModelRef]:
    """Mesh files under ``root`` (recursively), sorted by key.

    Args:
        root: folder to search; hidden files and folders are ignored.
        extensions: file extensions (case-insensitive, without dot).
        category: fixed category name for every file; None takes the name of
            each file's immediate parent folder.
        categories: keep only these categories (None keeps all).
        denylist, test_fraction, val_fraction, split_overrides, test_only: as
            in :func:`list_shapenet`; keys are paths relative to ``root``
            (POSIX separators), the hash split applies to them.

    Returns:
        ModelRefs with ``path`` the file, ``root`` its folder, ``synset`` None.
    """
    root = Path(root)
    if not root.is_dir():
        raise SourceError(f"folder source {root} is not a folder")
    _check_fractions(test_fraction, val_fraction)
    exts = {e.lower().lstrip(".") for e in extensions}
    if not exts:
        raise SourceError("extensions: give at least one mesh file extension")
    keep = None if categories is None else ({categories} if isinstance(categories, str) else set(categories))
    test_cats = set(test_only)
    deny = resolve_denylist(denylist)
    overrides = _overrides(split_overrides)
    refs = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for fname in sorted(filenames):
            if fname.startswith(".") or "." not in fname or fname.rsplit(".", 1)[-1].lower() not in exts:
                continue
            p = Path(dirpath) / fname
            key = p.relative_to(root).as_posix()
            if key in deny:
                continue
            cat = category if category is not None else (p.parent.name if p.parent != root else root.name)
            if keep is not None and cat not in keep:
                continue
            split = listed_split(key, cat, overrides, test_cats, test_fraction, val_fraction)
            refs.append(ModelRef(key=key, category=cat, split=split, path=str(p), root=str(p.parent)))
    refs.sort(key=lambda r: r.key)
    return refs
