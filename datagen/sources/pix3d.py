"""Pix3D (``pix3d.json``), one reference per real image: :func:`list_pix3d`; the poses of its
records (:func:`pose_problem`, the conversion to the project's camera).

Pix3D's conventions (its ``pix3d.json`` fields and its Blender rendering demo)
----------------------------------------------------------------------------
* ``rot_mat`` (3 x 3) and ``trans_mat`` (3) place the model in the camera's
  world: ``w = R v + t``, ``v`` the vertex as written in ``model.obj``. Blender's
  OBJ import records its axis change (forward -Z, up Y) in the object's
  ``matrix_world`` only, and the demo then overwrites ``matrix_world`` with
  ``T R``: the axis change does not apply (:data:`BLENDER_OBJ_IMPORT_AXES` is
  what it would have been; the tests show that applying it misplaces the model).
* The camera sits at the world origin with Euler rotation (0, pi, 0): it looks
  along world +z, its image right is world -x and its image up world +y. In
  OpenCV axes (x right, y down, z forward): ``x_cam = diag(-1, -1, 1) w``.
* ``focal_length`` is in mm on a sensor 32 mm wide fitted to the image width:
  ``f = focal_length / 32 * W`` pixels, square pixels, principal point at the
  image centre ``(W / 2, H / 2)`` (pixel ``u`` covers ``[u, u + 1)``).

So the photo's camera, in the model file's own frame, is ``K = [[f, 0, W/2], [0,
f, H/2], [0, 0, 1]]`` and ``E = [D R | D t]`` with ``D = diag(-1, -1, 1)``
(:func:`photo_intrinsics`, :func:`photo_extrinsic`). Our object frame is the
normalised one (``v' = (v - centre) / diagonal``, docs/DESIGN.md): the same
camera there is ``[D R | D (R centre + t) / diagonal]`` (depths in object units;
:func:`to_object_frame`).

Photographs as input views (preparation, aligned ground truth): :mod:`datagen.sources.pix3d_photos`.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from common import camera
from .denylist import resolve_denylist
from .refs import ModelRef, SourceError, _skip, make_extra

logger = logging.getLogger(__package__)

#: Pix3D categories that are among the 13 training categories.
PIX3D_SEEN: tuple[str, ...] = ("chair", "sofa", "table")
#: Pix3D categories never trained on.
PIX3D_UNSEEN: tuple[str, ...] = ("bed", "bookcase", "desk", "misc", "tool", "wardrobe")
#: the test images the paper keeps, seen and unseen categories (truncated, occluded and slightly
#: occluded ones dropped)
PAPER_IMAGES = {"seen": 4476, "unseen": 1048}

#: Width of the sensor Pix3D's focal lengths refer to, in mm.
SENSOR_WIDTH_MM = 32.0
#: OpenCV camera axes from the world axes of Pix3D's Blender camera (rotation (0, pi, 0)).
CAMERA_AXES = np.diag([-1.0, -1.0, 1.0])
#: Blender's OBJ import axis change (forward -Z, up Y): ``blender = A @ obj``. Pix3D's poses do
#: NOT include it (see the module docstring); kept to show what the wrong convention gives.
BLENDER_OBJ_IMPORT_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: Largest |R R^T - I| of an accepted rotation.
ORTHONORMAL_TOLERANCE = 1e-3


def photo_intrinsics(focal_length_mm: float, width: int, height: int) -> np.ndarray:
    """(3, 3) intrinsics of a Pix3D photo: ``f = focal_length / 32 * W``, principal point at the centre."""
    f = float(focal_length_mm) / SENSOR_WIDTH_MM * float(width)
    return camera.pinhole_intrinsics(f, width, height)


def photo_extrinsic(rot_mat, trans_mat) -> np.ndarray:
    """(4, 4) OpenCV world-to-camera matrix of a Pix3D pose, in the model file's own frame."""
    return camera.extrinsic_matrix(CAMERA_AXES @ np.asarray(rot_mat, dtype=np.float64).reshape(3, 3),
                                   CAMERA_AXES @ np.asarray(trans_mat, dtype=np.float64).reshape(3))


def to_object_frame(E_file: np.ndarray, centre, diagonal: float) -> np.ndarray:
    """The camera ``E_file`` (model file's frame) in the normalised object frame
    ``v' = (v - centre) / diagonal``: ``[R | (R centre + t) / diagonal]``."""
    E = np.array(E_file, dtype=np.float64)
    E[:3, 3] = (E[:3, :3] @ np.asarray(centre, dtype=np.float64) + E[:3, 3]) / float(diagonal)
    return E


def from_object_frame(E_obj: np.ndarray, centre, diagonal: float) -> np.ndarray:
    """Inverse of :func:`to_object_frame`."""
    E = np.array(E_obj, dtype=np.float64)
    E[:3, 3] = E[:3, 3] * float(diagonal) - E[:3, :3] @ np.asarray(centre, dtype=np.float64)
    return E


def pose_fields(rotation: np.ndarray, translation: np.ndarray, K: np.ndarray, width: int) -> dict:
    """Pix3D's ``rot_mat``, ``trans_mat`` and ``focal_length`` of an OpenCV camera in the model
    file's frame (inverse of :func:`photo_extrinsic` and :func:`photo_intrinsics`)."""
    return {"rot_mat": (CAMERA_AXES @ np.asarray(rotation, np.float64)).tolist(),
            "trans_mat": (CAMERA_AXES @ np.asarray(translation, np.float64)).tolist(),
            "focal_length": float(K[0, 0]) * SENSOR_WIDTH_MM / float(width)}


def _numbers(value, shape) -> np.ndarray | None:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if a.shape != shape or a.dtype == object:
        return None
    return a


def pose_problem(rec) -> str | None:
    """Why a Pix3D record's pose cannot place its model in its photo (one line), or None."""
    R = _numbers(rec.get("rot_mat"), (3, 3))
    t = _numbers(rec.get("trans_mat"), (3,))
    f = rec.get("focal_length")
    if R is None:
        return "rot_mat must be a 3 x 3 list of numbers"
    if t is None:
        return "trans_mat must be a list of 3 numbers"
    if isinstance(f, bool) or not isinstance(f, (int, float)):
        return "focal_length must be a number (mm)"
    if not (np.isfinite(R).all() and np.isfinite(t).all() and math.isfinite(f)):
        return "the pose has non-finite values (rot_mat, trans_mat or focal_length)"
    if f <= 0:
        return f"focal_length must be positive, got {f}"
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > ORTHONORMAL_TOLERANCE:
        return f"rot_mat is not orthonormal (max |R R^T - I| = {err:.2e})"
    if np.linalg.det(R) < 0:
        return "rot_mat is a reflection (determinant -1), not a rotation"
    if t[2] <= 0:
        return f"the object is behind the camera (trans_mat z = {t[2]:g} <= 0)"
    size = rec.get("img_size")
    if size is not None and not (isinstance(size, (list, tuple)) and len(size) == 2
                                 and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in size)):
        return f"img_size must be [width, height] in pixels, got {size!r}"
    return None


_PIX3D_REQUIRED = ("img", "category", "mask", "model", "truncated", "occluded")
_PIX3D_KEEP = ("img_size", "bbox", "focal_length", "cam_position", "inplane_rotation", "rot_mat", "trans_mat")


def _inside_root(root: Path, rel: str, where: str, field: str) -> Path:
    """``root / rel``, refused when it is absolute or leaves ``root`` (after symlinks)."""
    p = root / rel
    try:
        inside = not Path(rel).is_absolute() and p.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError):  # a symlink loop
        inside = False
    if not inside:
        raise SourceError(f"{where}: {field} path {rel!r} leaves the Pix3D root {root}; refused")
    return p


def _printable(text: str) -> str:
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace") \
        if isinstance(text, str) else repr(text)


def _pix3d_problem(root: Path, rec) -> tuple[str | None, tuple]:
    """Why a pix3d.json record cannot be used (one line) or None, and its (img, mask, model) paths."""
    if not isinstance(rec, Mapping):
        return "record is not a JSON object", ()
    lacking = [k for k in _PIX3D_REQUIRED if k not in rec]
    if lacking:
        return f"record lacks the fields {lacking}", ()
    for k in ("img", "category", "mask", "model"):
        if not isinstance(rec[k], str) or not rec[k]:
            return f"field {k!r} must be a non-empty string, got {_printable(rec[k])!r}", ()
        try:
            rec[k].encode("utf-8")
        except UnicodeEncodeError:
            return f"field {k!r} is not valid UTF-8: {_printable(rec[k])}", ()
    paths = []
    for k in ("img", "mask", "model"):
        try:
            paths.append(_inside_root(root, rec[k], "record", k))
        except SourceError:
            return f"{k} path {rec[k]!r} leaves the Pix3D root; refused", ()
    missing = [rec[k] for k, p in zip(("img", "mask", "model"), paths) if not p.is_file()]
    if missing:
        return f"missing files {missing}", ()
    problem = pose_problem(rec)
    if problem:
        return problem, ()
    return None, tuple(paths)


def list_pix3d(
    root: str | os.PathLike,
    categories: Iterable[str] | str | None = None,
    *,
    drop_slightly_occluded: bool = True,
    denylist: Iterable[str] | str | os.PathLike | None = None,
    skipped: list | None = None,
) -> list[ModelRef]:
    """Pix3D test images with their models, from ``<root>/pix3d.json``, sorted by key.

    Images marked ``truncated``, ``occluded`` or (with ``drop_slightly_occluded``, the default)
    ``slightly_occluded`` are dropped, following the paper (which follows 3D-LMNet's loader and
    Pix3D's own evaluation, both of which drop slightly occluded images too; the paper counts
    :data:`PAPER_IMAGES` kept). The log gives the images kept per category. A record that cannot be
    used is skipped (logged, and ``(record, reason)`` appended to ``skipped``,
    one line): it lacks a required field or has one of the wrong type, a path
    that is not valid UTF-8 or leaves ``root``, a missing image, mask or model
    file, or a pose that cannot place the model in the photo
    (:func:`pose_problem`: non-finite values, a rotation that is
    not orthonormal, the object behind the camera). What needs the pixels (a
    mask that is empty or of another size than its photo) is checked when the
    row is built, and fails that row with the reason.

    Returns:
        One ModelRef per image, split ``"test"``: ``key =
        "pix3d/<category>/<model name>/<image stem>"`` (the model name is the
        model's folder below ``model/<category>/``, plus the file stem when that
        is not ``model``), ``path`` the absolute model OBJ, ``root`` its folder,
        ``extra``: ``image``, ``mask`` (absolute paths), ``model_key``
        (``"pix3d/<category>/<model name>"``), ``seen`` (category in
        :data:`PIX3D_SEEN`), ``truncated``, ``occluded``, ``slightly_occluded``,
        ``focal_length`` (mm), ``rot_mat``, ``trans_mat`` and, where present,
        ``img_size`` (w, h), ``bbox`` (x0, y0, x1, y1 pixels), ``cam_position``,
        ``inplane_rotation`` (rad).
    """
    root = Path(root)
    jpath = root / "pix3d.json"
    records = _read_index(jpath)
    keep = _kept_categories(categories)
    deny = resolve_denylist(denylist)
    refs = []
    seen_keys: set[str] = set()
    n_dropped = 0
    for i, rec in enumerate(records):
        where = f"{jpath} record {i}"
        if isinstance(rec, Mapping) and isinstance(rec.get("img"), str):
            where += f" ({_printable(rec['img'])})"
        if isinstance(rec, Mapping) and isinstance(rec.get("category"), str) and rec["category"] not in keep:
            continue
        if isinstance(rec, Mapping) and all(k in rec for k in _PIX3D_REQUIRED) and (
                rec["truncated"] or rec["occluded"] or (drop_slightly_occluded and rec.get("slightly_occluded"))):
            n_dropped += 1
            continue
        problem, paths = _pix3d_problem(root, rec)
        if problem:
            _skip(skipped, where, problem)
            continue
        model_key, key = _pix3d_keys(rec)
        if key in deny or model_key in deny:
            continue
        if key in seen_keys:
            _skip(skipped, where, f"duplicate image key {key}")
            continue
        seen_keys.add(key)
        try:
            ref = _pix3d_ref(rec, paths, model_key, key)
        except (SourceError, TypeError) as exc:
            _skip(skipped, where, f"unusable field values ({' '.join(str(exc).split())})")
            continue
        refs.append(ref)
    logger.info("Pix3D: %d images kept, %d truncated/occluded%s dropped, %d skipped", len(refs), n_dropped,
                "/slightly occluded" if drop_slightly_occluded else "", len(skipped) if skipped is not None else -1)
    kept = kept_counts(refs)
    for group in ("seen", "unseen"):
        if kept[group]:
            logger.info("Pix3D %s images kept: %d (%s; the paper: %d)", group, sum(kept[group].values()),
                        ", ".join(f"{c} {n}" for c, n in kept[group].items()), PAPER_IMAGES[group])
    refs.sort(key=lambda r: r.key)
    return refs


def _read_index(jpath: Path) -> list:
    """The records of ``pix3d.json`` (SourceError when it is unreadable or no list)."""
    try:
        # names that are not valid UTF-8 survive as surrogate escapes and refuse their own record only
        records = json.loads(jpath.read_bytes().decode("utf-8", "surrogateescape"))
    except (OSError, ValueError) as exc:
        raise SourceError(f"Pix3D index {jpath}: cannot read ({exc})") from None
    if not isinstance(records, list):
        raise SourceError(f"Pix3D index {jpath}: expected a list of records")
    return records


def _kept_categories(categories) -> set[str]:
    """The Pix3D categories to list (all when None; SourceError naming unknown ones)."""
    known = set(PIX3D_SEEN) | set(PIX3D_UNSEEN)
    if categories is None:
        return known
    keep = {categories} if isinstance(categories, str) else set(categories)
    unknown = keep - known
    if unknown:
        raise SourceError(f"categories: unknown Pix3D categories {sorted(unknown)}; known: {sorted(known)}")
    return keep


def _pix3d_keys(rec) -> tuple[str, str]:
    """(model key, image key) of a usable record: ``pix3d/<category>/<model name>`` and that
    plus ``/<image stem>``."""
    mrel = Path(rec["model"])
    parts = mrel.parts
    if len(parts) >= 4 and parts[0] == "model":
        name = "/".join(parts[2:-1])
    else:
        name = mrel.parent.as_posix()
    if mrel.stem != "model":
        name = f"{name}/{mrel.stem}"
    model_key = f"pix3d/{rec['category']}/{name}"
    return model_key, f"{model_key}/{Path(rec['img']).stem}"


def _pix3d_ref(rec, paths: tuple, model_key: str, key: str) -> ModelRef:
    """The ModelRef of a usable record (SourceError or TypeError for unusable field values)."""
    cat = rec["category"]
    img, mask, model = paths
    info = {k: rec[k] for k in _PIX3D_KEEP if k in rec and rec[k] is not None}
    extra = make_extra(
        image=str(img),
        mask=str(mask),
        model_key=model_key,
        seen=cat in PIX3D_SEEN,
        truncated=bool(rec["truncated"]),
        occluded=bool(rec["occluded"]),
        slightly_occluded=bool(rec.get("slightly_occluded", False)),
        **info,
    )
    return ModelRef(key=key, category=cat, split="test", path=str(model), root=str(model.parent), extra=extra)


def kept_counts(refs) -> dict:
    """The images of Pix3D refs per category, seen and unseen: ``{"seen": {category: n},
    "unseen": {category: n}, "paper": PAPER_IMAGES}`` (a build's manifest ``pix3d_images``)."""
    out: dict = {"seen": {}, "unseen": {}}
    for r in refs:
        d = out["seen" if r.category in PIX3D_SEEN else "unseen"]
        d[r.category] = d.get(r.category, 0) + 1
    return {"seen": dict(sorted(out["seen"].items())), "unseen": dict(sorted(out["unseen"].items())),
            "paper": dict(PAPER_IMAGES)}
