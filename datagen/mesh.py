"""Mesh loading, validation, normalisation and coloured surface sampling.

Formats: OBJ (+ MTL: one :class:`MeshPart` per ``usemtl`` material, ``map_Kd``
textures and ``Kd`` colours kept per material), PLY (vertex or face colours,
optional texture), OFF, STL, GLB / glTF (``baseColorTexture``,
``baseColorFactor``, vertex colours; scene node transforms applied).
OBJ is read by a small vectorised numpy parser (ShapeNet files have many
groups, unused ``vt``, faces with and without ``vt``, negative indices and
polygons); where its token counts disagree, a line-by-line pass decides (it
names a bad line, or its values are used). It is kept over trimesh's OBJ reader
because that is not faster (1.2M textured faces in 4 materials, 89 MB: 2.7 to
3.3 s here with validation, trimesh 2.7 to 3.0 s without), it reads
tab-separated lines as nothing and refuses ``#`` comments after a face, and
its MTL and image look-ups would need our confinement wrapped around them. The other formats go through trimesh.

Every bad input raises :class:`MeshError` naming the file and the problem.
Texture files are confined to a ``root`` folder (default: the mesh file's
folder): a texture path that resolves, after symlinks, outside it is refused
before it is opened.

Missing materials (common in real ShapeNet copies): a missing MTL file or
texture image does not refuse the model. It loads with a default material and
``Mesh.degraded`` says why, one line per missing file: a part whose texture is
missing takes its material's ``Kd`` (glTF: ``baseColorFactor``), or
:data:`~datagen.meshdata.DEFAULT_COLOR` (neutral grey 0.7) when there is none;
every material of a missing MTL file takes the grey. ``strict_materials=True``
refuses such a model instead. A texture that exists but is not a decodable
image, or lies outside ``root``, is refused either way.

Frames: all coordinates are in the object frame; :func:`normalise` centres the
bounding box of the vertices that faces use on the origin and scales its
diagonal to 1 (docs/DESIGN.md, "Frames and units").
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import struct
import warnings
from pathlib import Path

import numpy as np

from datagen import limits
from datagen.errors import InputError, expected
from datagen.meshdata import DEFAULT_COLOR, Mesh, MeshPart

log = logging.getLogger(__name__)

#: Default limit on the number of triangles of a model (the cap in force: :func:`datagen.limits.max_faces`).
MAX_FACES = limits.FACES.default
#: Default largest texture, in pixels (the cap in force: :func:`datagen.limits.max_image_pixels`).
MAX_TEXTURE_PIXELS = limits.IMAGE_PIXELS.default
#: Files larger than this are streamed once to count face lines before parsing.
_PRECOUNT_BYTES = 32 * 1024 * 1024
#: A face is degenerate when twice its area is at most this times the squared
#: bounding-box diagonal (or exactly zero, or it repeats a vertex).
_DEGENERATE_REL = 1e-20

SUPPORTED_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")


def display_path(path) -> str:
    """A printable form of ``path`` (str, bytes or PathLike), even for non-UTF-8 names.

    Undecodable bytes appear as ``\\xNN`` escapes.
    """
    try:
        s = os.fsdecode(os.fspath(path))
    except TypeError:
        s = str(path)
    return s.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


@expected
class MeshError(ValueError):
    """A mesh file (or in-memory mesh) that cannot be used.

    Attributes:
        path: the file, as a str (``os.fsdecode`` of the given path; may hold
            surrogate escapes for non-UTF-8 names, so it can be opened again).
        problem: one-line description of what is wrong.

    ``str(e)`` is ``"<printable path>: <problem>"``.
    """

    def __init__(self, path, problem: str):
        try:
            self.path = os.fsdecode(os.fspath(path))
        except TypeError:
            self.path = str(path)
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{display_path(self.path)}: {self.problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem))


def _capped(mesh_path, check, *args, what: str | None = None):
    """``check(*args)`` of :mod:`datagen.limits`; its refusal becomes a MeshError naming the mesh."""
    try:
        return check(*args)
    except InputError as e:
        raise MeshError(mesh_path, f"{what}: {e.problem}" if what else e.problem) from None


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if len(text) > 200:
        text = text[:197] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# ----------------------------------------------------------------------------
# public API


def load_mesh(path, *, root=None, max_faces: int | None = None, strict_materials: bool = False) -> Mesh:
    """Load a mesh file into a :class:`Mesh`, one part per material.

    Args:
        path: the mesh file (str, bytes or PathLike); format from its suffix
            (``.obj .ply .off .stl .glb .gltf``, case-insensitive).
        root: folder the model may read from (textures, MTL, glTF buffers);
            default: the mesh file's folder. ShapeNetCore v2 passes
            ``<synset>/<id>`` because its MTL refers to ``../images/``.
        max_faces: refuse models with more triangles than this (after
            triangulating polygons and expanding glTF instances); default the
            cap of :mod:`datagen.limits` (``DENSEPC_MAX_FACES``). File size and
            texture pixels are capped there too, before anything is decoded.
        strict_materials: refuse a model whose MTL file or texture image is
            missing instead of loading it with the default material.

    Returns:
        Mesh in the file's own frame and units (not normalised). Parts keep
        only the vertices their faces use; degenerate faces are dropped (count
        logged). Vertices (n, 3) float64, faces (m, 3) int64, uv (n, 2)
        float64 OBJ convention or None, vertex_colors (n, 3) float32 or None,
        color (3,) float32, texture (h, w, 3) uint8 or None; ``degraded``
        lists the missing material files (module docstring).

    Raises:
        MeshError: for every bad input (missing/empty/unparseable file, no
            faces, non-finite vertices, out-of-range indices, zero total area,
            too many faces, texture outside ``root``, undecodable texture;
            with ``strict_materials`` a missing MTL file or texture).
    """
    fpath = Path(os.fsdecode(os.fspath(path)))
    if not fpath.exists():
        raise MeshError(fpath, "no such file")
    if not fpath.is_file():
        raise MeshError(fpath, "not a regular file")
    size = _capped(fpath, limits.check_file_bytes, fpath)
    if size == 0:
        raise MeshError(fpath, "empty file (0 bytes)")
    suffix = fpath.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise MeshError(fpath, f"unsupported format {suffix or '(no suffix)'!r}; expected one of {SUPPORTED_SUFFIXES}")
    root_path = Path(os.fsdecode(os.fspath(root))) if root is not None else fpath.parent
    try:
        root_resolved = root_path.resolve(strict=True)
    except OSError as e:
        raise MeshError(fpath, f"model root folder {display_path(root_path)} is not usable: {_one_line(e)}") from None
    if max_faces is None:
        max_faces = _capped(fpath, limits.max_faces)
    if max_faces <= 0:
        raise ValueError(f"max_faces must be positive, got {max_faces}")

    degraded: list[str] = []
    if suffix == ".obj":
        parts = _load_obj(fpath, root_resolved, max_faces, size, degraded)
    else:
        parts = _load_with_trimesh(fpath, suffix, root_resolved, max_faces, size, degraded)
    degraded = list(dict.fromkeys(degraded))
    if degraded and strict_materials:
        raise MeshError(fpath, "; ".join(degraded) + " (strict materials)")
    for reason in degraded:
        log.warning("%s: %s; rendering with the default material", display_path(fpath), reason)
    mesh = Mesh(parts=parts, source=os.fsdecode(os.fspath(fpath)), degraded=tuple(degraded))
    return _clean_mesh(mesh, max_faces)


def validate_mesh(mesh: Mesh, *, max_faces: int | None = None) -> Mesh:
    """Check a :class:`Mesh` and return a cleaned copy.

    Checks array shapes and dtypes, finite vertices, face indices in range,
    positive total area and the face count; drops degenerate faces and unused
    vertices. Raises :class:`MeshError` naming ``mesh.source``.
    """
    return _clean_mesh(mesh, max_faces)


def normalise(mesh: Mesh) -> Mesh:
    """A new Mesh centred on its bounding-box centre with a unit box diagonal.

    The box is that of the vertices that faces use, over all parts. Computed
    in float64: ``v' = (v - centre) / diagonal``. Texture, uv and colours are
    shared with the input (not copied).

    Raises:
        MeshError: no faces, non-finite bounds or a zero diagonal.
    """
    if not mesh.parts or mesh.n_faces == 0:
        raise MeshError(mesh.source, "mesh has no faces")
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for p in mesh.parts:
        if len(p.faces):
            used = np.asarray(p.vertices, dtype=np.float64)[np.unique(p.faces)]
            lo = np.minimum(lo, used.min(0))
            hi = np.maximum(hi, used.max(0))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise MeshError(mesh.source, "non-finite bounding box")
    centre = (lo + hi) * 0.5
    extent = hi - lo
    # Scale the extent before the norm so that 1e300-sized boxes do not overflow.
    scale = np.abs(extent).max()
    diag = scale * np.linalg.norm(extent / scale) if scale > 0 else 0.0
    if not np.isfinite(diag) or diag <= 0:
        raise MeshError(mesh.source, "bounding box has zero diagonal")
    parts = []
    for p in mesh.parts:
        v = (np.asarray(p.vertices, dtype=np.float64) - centre) / diag
        parts.append(
            MeshPart(
                vertices=v,
                faces=p.faces,
                uv=p.uv,
                vertex_colors=p.vertex_colors,
                color=p.color,
                texture=p.texture,
                name=p.name,
            )
        )
    return Mesh(parts=parts, source=mesh.source, degraded=mesh.degraded)


def prepare_mesh(path, **kw) -> Mesh:
    """``normalise(validate_mesh(load_mesh(path, **kw)))``: the mesh every stage uses."""
    mesh = load_mesh(path, **kw)
    return normalise(validate_mesh(mesh, max_faces=kw.get("max_faces")))


try:  # optional compiled texture lookup
    import numba as _numba
except Exception:  # pragma: no cover - exercised where numba is absent
    _numba = None

if _numba is not None:

    @_numba.njit(cache=True, nogil=True)
    def _bilinear_nb(image, x0, y0, x1, y1, fx, fy, out):  # pragma: no cover - compiled
        """The numpy path's float32 arithmetic per point, reading the image directly (no packing)."""
        for i in range(len(x0)):
            a, b, c, d = (y0[i], x0[i]), (y0[i], x1[i]), (y1[i], x0[i]), (y1[i], x1[i])
            for ch in range(3):
                c00 = np.float32(image[a[0], a[1], ch])
                c10 = np.float32(image[b[0], b[1], ch])
                c01 = np.float32(image[c[0], c[1], ch])
                c11 = np.float32(image[d[0], d[1], ch])
                top = c00 + fx[i] * (c10 - c00)
                bot = c01 + fx[i] * (c11 - c01)
                v = (top + fy[i] * (bot - top)) * np.float32(1.0 / 255.0)
                out[i, ch] = min(max(v, np.float32(0.0)), np.float32(1.0))
else:  # pragma: no cover
    _bilinear_nb = None


if _numba is not None:

    @_numba.njit(cache=True, nogil=True)
    def _interp_nb(base, d1, d2, w1, w2, idx, out):  # pragma: no cover - compiled
        for i in range(len(idx)):
            k = idx[i]
            for j in range(base.shape[1]):
                out[i, j] = (base[k, j] + d1[k, j] * w1[i, 0]) + d2[k, j] * w2[i, 0]
else:  # pragma: no cover
    _interp_nb = None


def _interp(base, d1, d2, w1, w2, idx, backend: str = "auto"):
    """``base[idx] + d1[idx] * w1 + d2[idx] * w2`` (rows; w1, w2 (n, 1)), in that order of operations.

    The compiled loop gives the numpy result bit for bit (no fused multiply-add), without
    the four (n, C) temporaries.
    """
    if backend == "auto" and _interp_nb is not None:
        out = np.empty((len(idx), base.shape[1]), base.dtype)
        _interp_nb(np.ascontiguousarray(base), np.ascontiguousarray(d1, base.dtype),
                   np.ascontiguousarray(d2, base.dtype), np.ascontiguousarray(w1, base.dtype),
                   np.ascontiguousarray(w2, base.dtype), np.ascontiguousarray(idx, np.int64), out)
        return out
    out = np.take(base, idx, axis=0)
    t = np.take(d1, idx, axis=0)
    t *= w1
    out += t
    t = np.take(d2, idx, axis=0)
    t *= w2
    out += t
    return out


def sample_texture(image: np.ndarray, uv: np.ndarray, backend: str = "auto") -> np.ndarray:
    """Bilinear, wrapped (repeat) texture lookup.

    Args:
        image: (h, w, 3) uint8 texture, row 0 is the top of the image (v = 1).
        uv: (n, 2) texture coordinates, OBJ convention (v = 0 is the bottom
            row). Texel (i, j) (column i, row j) has its centre at
            ``((i + 0.5) / w, 1 - (j + 0.5) / h)``.
        backend: "auto" (compiled when numba is available: reads the image in place, so
            the cost does not grow with the texture's size) or "numpy"; both give the same.

    Returns:
        (n, 3) float32 colours in [0, 1].
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] < 3 or image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"image must be (h, w, 3), got shape {image.shape}")
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv must be (n, 2), got shape {uv.shape}")
    h, w = image.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = (1.0 - uv[:, 1]) * h - 0.5
    bad = ~(np.isfinite(x) & np.isfinite(y))
    if bad.any():
        x = np.where(bad, 0.0, x)
        y = np.where(bad, 0.0, y)
    x0f = np.floor(x)
    y0f = np.floor(y)
    fx = (x - x0f).astype(np.float32)
    fy = (y - y0f).astype(np.float32)
    x0 = x0f.astype(np.int64)
    y0 = y0f.astype(np.int64)
    # Wrap (repeat); the common case of uv in [0, 1] needs only the -1 -> w-1 fix.
    for q, size in ((x0, w), (y0, h)):
        if q.size and (q.min() < -1 or q.max() >= size):
            np.mod(q, size, out=q)
        else:
            q[q < 0] += size
    x1 = x0 + 1
    x1[x1 == w] = 0
    y1 = y0 + 1
    y1[y1 == h] = 0
    if backend == "auto" and _bilinear_nb is not None:
        out = np.empty((len(x0), 3), np.float32)
        _bilinear_nb(image, x0, y0, x1, y1, fx, fy, out)
        return out
    # One 32-bit word per texel (RGB + pad) so that each corner is one gather.
    rgba = np.zeros((h * w, 4), dtype=np.uint8)
    rgba[:, :3] = image[:, :, :3].reshape(h * w, 3)
    words = rgba.view(np.uint32).reshape(h * w)
    fx = fx[:, None]
    fy = fy[:, None]
    y0 = y0 * w
    y1 = y1 * w

    def corner(rows, cols):
        return np.take(words, rows + cols).view(np.uint8).reshape(-1, 4)[:, :3].astype(np.float32)

    c00 = corner(y0, x0)
    c10 = corner(y0, x1)
    top = c00 + fx * (c10 - c00)
    c01 = corner(y1, x0)
    c11 = corner(y1, x1)
    bot = c01 + fx * (c11 - c01)
    out = top + fy * (bot - top)
    out *= np.float32(1.0 / 255.0)
    np.clip(out, 0.0, 1.0, out=out)
    return out


def sample_surface(mesh: Mesh, n: int, seed_or_rng=0):
    """Area-weighted uniform samples of the surface with colours and normals.

    Every point picks a triangle with probability proportional to its area
    (over all parts), then a uniform barycentric position in it. Colour: the
    part's texture at the interpolated uv (bilinear, wrapped) if the part has
    both, else the interpolated vertex colour, else the part's colour.

    Args:
        mesh: the mesh (object frame).
        n: number of points (>= 0).
        seed_or_rng: int seed or ``numpy.random.Generator``; the same seed
            gives the same points.

    Returns:
        positions (n, 3) float64 object frame, colors (n, 3) float32 in [0, 1],
        normals (n, 3) float64 unit geometric normals of the sampled faces
        (right-hand rule on the face's vertex order).
    """
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    rng = seed_or_rng if isinstance(seed_or_rng, np.random.Generator) else np.random.default_rng(seed_or_rng)
    # Per-face arrays over all parts: first corner, edges, unit normal, and
    # the colour at the corners (base + two deltas) for untextured parts.
    A, E1, E2, N, CA, CB, CC, areas, textured = [], [], [], [], [], [], [], [], []
    n_face = 0
    for p in mesh.parts:
        m = len(p.faces)
        if m == 0:
            continue
        v = np.asarray(p.vertices, dtype=np.float64)
        f = np.asarray(p.faces, dtype=np.int64)
        a = np.take(v, f[:, 0], axis=0)
        e1 = np.take(v, f[:, 1], axis=0) - a
        e2 = np.take(v, f[:, 2], axis=0) - a
        cr = np.cross(e1, e2)
        area2 = np.linalg.norm(cr, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = cr / area2[:, None]
        A.append(a)
        E1.append(e1)
        E2.append(e2)
        N.append(unit)
        areas.append(area2)
        if p.texture is not None and p.uv is not None:
            textured.append((n_face, m, p, f))
            zeros = np.zeros((m, 3), dtype=np.float32)
            CA.append(zeros)
            CB.append(zeros)
            CC.append(zeros)
        elif p.vertex_colors is not None:
            vc = np.asarray(p.vertex_colors, dtype=np.float32)
            ca = np.take(vc, f[:, 0], axis=0)
            CA.append(ca)
            CB.append(np.take(vc, f[:, 1], axis=0) - ca)
            CC.append(np.take(vc, f[:, 2], axis=0) - ca)
        else:
            CA.append(np.broadcast_to(np.asarray(p.color, dtype=np.float32)[:3], (m, 3)))
            zeros = np.zeros((m, 3), dtype=np.float32)
            CB.append(zeros)
            CC.append(zeros)
        n_face += m
    if not areas:
        raise MeshError(mesh.source, "mesh has no faces")
    all_area = np.concatenate(areas)
    total = all_area.sum()
    if not np.isfinite(total) or total <= 0:
        raise MeshError(mesh.source, "zero total surface area")
    if n == 0:
        return np.empty((0, 3)), np.empty((0, 3), np.float32), np.empty((0, 3))
    # Exactly n i.i.d. categorical draws: multinomial counts per face (samples
    # sorted by face), then a random order. Output row q holds sorted sample
    # perm[q]; sorted sample i sits in output row inv[i].
    counts = rng.multinomial(n, all_area / total)
    fi_sorted = np.repeat(np.arange(n_face), counts)
    perm = rng.permutation(n)
    fo = np.take(fi_sorted, perm)
    r = rng.random((n, 2))
    flip = (r[:, 0] + r[:, 1]) > 1.0
    np.subtract(1.0, r, out=r, where=flip[:, None])
    r1 = np.ascontiguousarray(r[:, 0:1])
    r2 = np.ascontiguousarray(r[:, 1:2])

    def interp(base, d1, d2, w1, w2, idx):
        return _interp(base, d1, d2, w1, w2, idx)

    cat = np.concatenate
    positions = interp(cat(A), cat(E1), cat(E2), r1, r2, fo)
    normals = np.take(cat(N), fo, axis=0)
    colors = interp(cat(CA), cat(CB), cat(CC), r1.astype(np.float32), r2.astype(np.float32), fo)
    if textured:
        inv = np.empty(n, dtype=np.int64)
        inv[perm] = np.arange(n)
        starts = np.concatenate([[0], np.cumsum(counts)])
        for f0, m, p, f in textured:
            s, e = int(starts[f0]), int(starts[f0 + m])
            if e == s:
                continue
            rows = inv[s:e]
            local = fi_sorted[s:e] - f0
            uv = np.asarray(p.uv, dtype=np.float64)
            ua = np.take(uv, f[:, 0], axis=0)
            ub = np.take(uv, f[:, 1], axis=0) - ua
            uc = np.take(uv, f[:, 2], axis=0) - ua
            uvs = interp(ua, ub, uc, np.take(r1, rows, axis=0), np.take(r2, rows, axis=0), local)
            colors[rows] = sample_texture(p.texture, uvs)
    np.clip(colors, 0.0, 1.0, out=colors)
    return positions, colors, normals


def sample_points(mesh: Mesh, n: int = 100_000, seed=0) -> np.ndarray:
    """(n, 6) float32: xyz (object frame) then rgb in [0, 1], from :func:`sample_surface`."""
    pos, col, _ = sample_surface(mesh, n, seed)
    out = np.empty((len(pos), 6), dtype=np.float32)
    out[:, :3] = pos
    out[:, 3:] = col
    return out


# ----------------------------------------------------------------------------
# validation shared by all formats


def _clean_mesh(mesh: Mesh, max_faces: int | None) -> Mesh:
    """Validate every part, drop degenerate faces and unused vertices."""
    src = mesh.source
    if not mesh.parts:
        raise MeshError(src, "no faces")
    checked = []
    for p in mesh.parts:
        v = np.asarray(p.vertices)
        f = np.asarray(p.faces)
        if v.ndim != 2 or v.shape[1] != 3:
            raise MeshError(src, f"part {p.name!r}: vertices must be (n, 3), got {v.shape}")
        if f.size == 0:
            continue
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshError(src, f"part {p.name!r}: faces must be (m, 3), got {f.shape}")
        if not np.issubdtype(f.dtype, np.integer):
            raise MeshError(src, f"part {p.name!r}: face indices must be integers, got {f.dtype}")
        f = f.astype(np.int64, copy=False)
        if f.min() < 0 or f.max() >= len(v):
            raise MeshError(
                src,
                f"part {p.name!r}: face index out of range (indices {f.min()}..{f.max()}, {len(v)} vertices)",
            )
        v = v.astype(np.float64, copy=False)
        checked.append((p, v, f))
    if not checked:
        raise MeshError(src, "no faces")
    n_tri = sum(len(f) for _, _, f in checked)
    if max_faces is not None and n_tri > max_faces:
        raise MeshError(src, f"too many faces: {n_tri} triangles, more than max_faces={max_faces}")

    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for p, v, f in checked:
        used = v[np.bincount(f.ravel(), minlength=len(v)) > 0]
        finite = np.isfinite(used).all(1)
        if not finite.all():
            raise MeshError(
                src,
                f"part {p.name!r}: non-finite vertex coordinates (NaN or inf) in {int((~finite).sum())} used vertices",
            )
        lo = np.minimum(lo, used.min(0))
        hi = np.maximum(hi, used.max(0))
    with np.errstate(over="ignore", invalid="ignore"):
        extent = hi - lo
    scale = float(np.abs(extent).max()) if np.isfinite(extent).all() else float("inf")
    diag = scale * float(np.linalg.norm(extent / scale)) if 0 < scale < float("inf") else scale
    if not diag < 1e150:  # its square (the degenerate-face test) must stay finite
        raise MeshError(src, f"vertex coordinates are too large (bounding box extent {extent.tolist()})")
    diag2 = diag ** 2

    parts = []
    dropped = 0
    for p, v, f in checked:
        a = v[f[:, 0]]
        cr = np.cross(v[f[:, 1]] - a, v[f[:, 2]] - a)
        area2 = np.linalg.norm(cr, axis=1)
        good = (area2 > _DEGENERATE_REL * diag2) & (area2 > 0)
        good &= (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        nbad = int(len(f) - good.sum())
        dropped += nbad
        if nbad:
            f = f[good]
        if len(f) == 0:
            continue
        mask = np.bincount(f.ravel(), minlength=len(v)) > 0
        if mask.all():  # already compact (the OBJ reader's parts are)
            used = np.arange(len(v))
            faces = f
        else:
            used = np.flatnonzero(mask)
            remap = np.cumsum(mask) - 1
            faces = remap[f].astype(np.int64)
        uv = None
        if p.uv is not None:
            uv = np.asarray(p.uv, dtype=np.float64)
            if uv.shape != (len(v), 2):
                raise MeshError(src, f"part {p.name!r}: uv must be ({len(v)}, 2), got {uv.shape}")
            uv = uv[used]
            bad_uv = ~np.isfinite(uv).all(1)
            if bad_uv.any():
                log.warning("%s: part %r: %d non-finite texture coordinates set to 0", display_path(src), p.name, int(bad_uv.sum()))
                uv = uv.copy()
                uv[bad_uv] = 0.0
        vc = None
        if p.vertex_colors is not None:
            vc = np.asarray(p.vertex_colors, dtype=np.float32)
            if vc.shape != (len(v), 3):
                raise MeshError(src, f"part {p.name!r}: vertex_colors must be ({len(v)}, 3), got {vc.shape}")
            vc = np.clip(np.nan_to_num(vc[used], nan=0.0), 0.0, 1.0)
        tex = p.texture
        if tex is not None:
            tex = np.asarray(tex)
            if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8 or tex.size == 0:
                raise MeshError(src, f"part {p.name!r}: texture must be (h, w, 3) uint8, got {tex.shape} {tex.dtype}")
        color = np.clip(np.nan_to_num(np.asarray(p.color, dtype=np.float32).reshape(-1)[:3], nan=0.7), 0, 1)
        if color.shape != (3,):
            raise MeshError(src, f"part {p.name!r}: color must have 3 values, got {np.asarray(p.color).shape}")
        parts.append(
            MeshPart(vertices=v[used], faces=faces, uv=uv, vertex_colors=vc, color=color, texture=tex, name=p.name)
        )
    if not parts:
        raise MeshError(src, f"zero total surface area: all {n_tri} faces are degenerate")
    if dropped:
        log.info("%s: dropped %d degenerate faces of %d", display_path(src), dropped, n_tri)
    return Mesh(parts=parts, source=src, degraded=tuple(mesh.degraded))


def _inside(path: Path, root: Path) -> bool:
    try:
        return path.is_relative_to(root)
    except (ValueError, TypeError):
        return False


def _resolve_confined(mesh_path: Path, base: Path, name: str, root: Path, what: str,
                      missing: list | None = None) -> Path | None:
    """Resolve ``name`` (relative to ``base``) and refuse it if it lies outside ``root``.

    Nothing is opened here; only ``os.path.realpath`` style resolution (which
    follows symlinks) and, for a missing file, a case-insensitive look-up of
    the name in its (confined) folder. A missing file raises, or, when
    ``missing`` is a list, appends the reason to it and returns None.
    """
    name = name.replace("\\", "/")
    if "\x00" in name:
        raise MeshError(mesh_path, f"{what} name {name!r} holds a NUL byte; refused")
    cand = Path(name)
    if not cand.is_absolute():
        cand = base / cand
    try:
        resolved = cand.resolve()
    except (OSError, RuntimeError, ValueError) as e:  # a symlink loop
        raise MeshError(mesh_path, f"{what} {name!r} cannot be resolved ({_one_line(e)}); refused") from None
    if not _inside(resolved, root):
        raise MeshError(
            mesh_path,
            f"{what} {name!r} resolves outside the model folder {display_path(root)}; refused",
        )
    if resolved.exists():
        return resolved
    # ShapeNet has a few names whose case differs from the file on disk.
    folder = resolved.parent
    if folder.is_dir():
        low = resolved.name.lower()
        for entry in folder.iterdir():
            if entry.name.lower() == low:
                try:
                    real = entry.resolve()
                except (OSError, RuntimeError) as e:
                    raise MeshError(mesh_path, f"{what} {name!r} cannot be resolved ({_one_line(e)}); refused") from None
                if not _inside(real, root):
                    raise MeshError(
                        mesh_path, f"{what} {name!r} resolves outside the model folder {display_path(root)}; refused"
                    )
                return real
    reason = f"missing {what} {name!r} (looked for {display_path(resolved)})"
    if missing is None:
        raise MeshError(mesh_path, reason)
    missing.append(reason)
    return None


def _open_image(path: Path):
    """Decode an image file under the pixel cap (kept separate so tests can watch what is opened)."""
    return limits.open_image(path, "texture")


def _read_texture(mesh_path: Path, tex_path: Path, cache: dict) -> np.ndarray:
    if tex_path in cache:
        return cache[tex_path]
    with _as_mesh_error(mesh_path, f"texture {display_path(tex_path)}"):
        with _open_image(tex_path) as im:
            arr = _pil_to_rgb(im)
    cache[tex_path] = arr
    return arr


@contextlib.contextmanager
def _as_mesh_error(mesh_path, shown: str):
    """Within: a cap refusal of :mod:`datagen.limits` or any image decoding error becomes a
    MeshError naming the mesh and ``shown`` (the texture)."""
    try:
        yield
    except MeshError:
        raise
    except InputError as e:
        raise MeshError(mesh_path, f"{shown}: {e.problem}") from None
    except Exception as e:  # PIL raises many types for bad data
        raise MeshError(mesh_path, f"{shown} is not a decodable image ({_one_line(e)})") from None


def _pil_to_rgb(im) -> np.ndarray:
    """(h, w, 3) uint8 from a PIL image of any mode (alpha dropped, 16-bit scaled)."""
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        a = np.asarray(im, dtype=np.float64)
        peak = 65535.0 if a.max() > 255 else 255.0
        g = np.clip(a / peak * 255.0 + 0.5, 0, 255).astype(np.uint8)
        arr = np.repeat(g[:, :, None], 3, axis=2)
    else:
        arr = np.asarray(im.convert("RGB"), dtype=np.uint8)
    if arr.ndim != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"decoded image has shape {arr.shape}")
    return np.ascontiguousarray(arr)


# ----------------------------------------------------------------------------
# OBJ


def _count_face_lines(path: Path, limit: int) -> int:
    """Count lines that start with ``f `` by streaming 1 MiB chunks; stops once past ``limit``."""
    pats = (b"\nf ", b"\nf\t")
    count = 0
    tail = b"\n"  # the file start counts as a line start
    with open(path, "rb") as fh:
        while True:
            chunk = fh.read(1 << 20)
            if not chunk:
                break
            joint = tail + chunk[:2]  # matches that straddle the chunk boundary
            count += sum(chunk.count(p) + joint.count(p) for p in pats)
            if count > limit:
                return count
            tail = chunk[-2:]
    return count


def _parse_floats(text: bytes):
    """Whitespace-separated floats, or None if any token is not a number."""
    if not text.strip():
        return np.empty(0, dtype=np.float64)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return np.fromstring(text, dtype=np.float64, sep=" ")
    except (ValueError, DeprecationWarning):
        return None


def _parse_ints(text: bytes):
    if not text.strip():
        return np.empty(0, dtype=np.int64)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return np.fromstring(text, dtype=np.int64, sep=" ")
    except (ValueError, DeprecationWarning, OverflowError):
        return None


class _ObjText:
    """The normalised bytes of an OBJ file and where each line starts and ends."""

    def __init__(self, data: bytes):
        self.data = data
        self.buf = np.frombuffer(data, dtype=np.uint8)
        nl = np.flatnonzero(self.buf == 10)
        self.starts = np.concatenate([[0], nl + 1])
        self.ends = np.concatenate([nl + 1, [len(data)]])

    def line(self, i: int) -> bytes:
        return self.data[self.starts[i] : self.ends[i]]

    def show(self, i: int) -> str:
        return _show(self.line(i))


def _show(line: bytes) -> str:
    s = line.decode("utf-8", "backslashreplace").strip()
    return repr(s[:60] + ("..." if len(s) > 60 else ""))


def _tokens_per_line(body: np.ndarray, n_lines: int):
    """Tokens per line of ``body`` ((nbytes,) uint8, lines ended by ``\n``) and the newline positions."""
    is_nl = body == 10
    nl_pos = np.flatnonzero(is_nl)
    is_sep = is_nl | (body == 32)
    if len(body):
        tok = np.flatnonzero(~is_sep[1:] & is_sep[:-1]) + 1
        if not is_sep[0]:
            tok = np.concatenate([[0], tok])
    else:
        tok = np.empty(0, np.int64)
    k = np.bincount(np.searchsorted(nl_pos, tok), minlength=n_lines)
    return k[:n_lines], nl_pos


def _parse_rows(path: Path, txt: _ObjText, body: np.ndarray, idx: np.ndarray, kind: str, min_cols: int) -> np.ndarray:
    """Numeric rows of ``v`` (at least 3 values) or ``vt`` (at least 1) lines.

    ``body`` holds those lines with their keyword blanked. Returns (n,
    min_cols) float64, or (n, 6) for ``v`` lines when every line has at least
    6 values (``v x y z r g b``). Missing ``vt`` values are 0.
    """
    n = len(idx)
    if n == 0:
        return np.empty((0, min_cols))
    k, _ = _tokens_per_line(body, n)
    vals = _parse_floats(body.tobytes())
    need = 3 if kind == "v" else 1
    if vals is None or len(vals) != int(k.sum()) or (k < need).any():
        # The vectorised pass disagrees: parse line by line, which is the authority
        # (a bad line is named; otherwise its values are used).
        per_line = []
        for i in idx:
            toks = txt.line(i).split(b"#", 1)[0].split(None, 1)
            x = _parse_floats(toks[1] if len(toks) > 1 else b"")
            if x is None or len(x) < need:
                raise MeshError(path, f"malformed {kind} line {i + 1}: {txt.show(i)} (truncated file?)")
            per_line.append(x)
        log.debug("%s: %s lines parsed line by line", display_path(path), kind)
        k = np.array([len(x) for x in per_line], dtype=np.int64)
        vals = np.concatenate(per_line)
    width = 6 if (kind == "v" and (k >= 6).all()) else min_cols
    if (k == width).all():
        return vals.reshape(n, width)
    first = np.concatenate([[0], np.cumsum(k)[:-1]])
    cols = np.arange(width)
    take = first[:, None] + cols[None, :]
    have = cols[None, :] < k[:, None]
    return np.where(have, vals[np.minimum(take, len(vals) - 1)], 0.0)


def _load_obj(path: Path, root: Path, max_faces: int | None, size: int, degraded: list) -> list[MeshPart]:
    if max_faces is not None and size > _PRECOUNT_BYTES:
        nf = _count_face_lines(path, max_faces)
        if nf > max_faces:
            raise MeshError(path, f"too many faces: more than {max_faces} face lines (max_faces={max_faces})")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise MeshError(path, f"cannot read file: {_one_line(e)}") from None
    if b"\x00" in data:
        raise MeshError(path, "binary data (NUL bytes), not a text OBJ file")
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    if b"\\\n" in data:
        data = data.replace(b"\\\n", b"  ")
    if b"\t" in data or b"\f" in data or b"\v" in data:
        data = data.replace(b"\t", b" ").replace(b"\f", b" ").replace(b"\v", b" ")
    txt = _ObjText(data)
    buf = np.frombuffer(data + b"   ", dtype=np.uint8)
    key = txt.starts.copy()  # where each line's keyword starts
    lead = np.flatnonzero(buf[key] == 32)
    for i in lead:  # lines with leading blanks (rare)
        ln = txt.line(i)
        key[i] += len(ln) - len(ln.lstrip(b" "))
    c0, c1, c2 = buf[key], buf[key + 1], buf[key + 2]
    is_v = (c0 == ord("v")) & (c1 == 32)
    is_vt = (c0 == ord("v")) & (c1 == ord("t")) & (c2 == 32)
    is_f = (c0 == ord("f")) & (c1 == 32)
    v_idx = np.flatnonzero(is_v)
    vt_idx = np.flatnonzero(is_vt)
    f_idx = np.flatnonzero(is_f)
    use_idx, use_names, libs = [], [], []
    for i in np.flatnonzero((c0 == ord("u")) | (c0 == ord("m"))):
        ln = txt.line(i).split(b"#", 1)[0].strip()
        if ln.startswith(b"usemtl"):
            use_idx.append(i)
            use_names.append(os.fsdecode(ln[6:].strip()) or "default")
        elif ln.startswith(b"mtllib"):
            libs.append(os.fsdecode(ln[6:].strip()))
    if len(v_idx) == 0 and len(f_idx) == 0:
        known = len(vt_idx) + int(np.isin(c0, (ord("#"), 10, 32, ord("g"), ord("o"), ord("s"))).sum())
        if known < 0.5 * len(txt.starts):
            raise MeshError(path, "not an OBJ file: no vertex or face lines")
        raise MeshError(path, "no faces (and no vertices)")

    # Blank each line's keyword (and any inline comment), then pull out the
    # bytes of each kind of line as one block for numpy's text parser.
    work = np.frombuffer(data, dtype=np.uint8).copy()
    kind = np.zeros(len(txt.starts), dtype=np.uint8)
    kind[is_v] = 1
    kind[is_vt] = 2
    kind[is_f] = 3
    for sel, width in ((is_v, 1), (is_vt, 2), (is_f, 1)):
        ks = key[sel]
        for j in range(width):
            work[ks + j] = 32
    hashes = np.flatnonzero(work == ord("#"))
    if len(hashes):
        line_of_hash = np.searchsorted(txt.starts, hashes, side="right") - 1
        keep = kind[line_of_hash] != 0
        for h, i in zip(hashes[keep], line_of_hash[keep]):
            if work[h] == ord("#"):  # not already blanked by an earlier '#' on the line
                work[h : txt.ends[i] - (1 if data[txt.ends[i] - 1 : txt.ends[i]] == b"\n" else 0)] = 32
    per_byte = np.repeat(kind, txt.ends - txt.starts)
    if len(data) and data[-1:] != b"\n":
        # (a list would promote the uint8 bytes to int64 and garble the text)
        work = np.concatenate([work, np.array([10], dtype=np.uint8)])
        per_byte = np.concatenate([per_byte, kind[-1:]])

    V = _parse_rows(path, txt, work[per_byte == 1], v_idx, "v", 3)
    if len(f_idx) == 0:
        raise MeshError(path, f"no faces ({len(v_idx)} vertices, no face lines)")
    if len(v_idx) == 0:
        raise MeshError(path, "no vertices")
    colors = None
    if V.shape[1] == 6:
        colors = V[:, 3:6].astype(np.float32)
        if colors.max() > 1.0:
            colors = colors / 255.0
    V = np.ascontiguousarray(V[:, :3])
    VT = _parse_rows(path, txt, work[per_byte == 2], vt_idx, "vt", 2)[:, :2] if len(vt_idx) else np.empty((0, 2))
    f_body = work[per_byte == 3]
    del work, per_byte

    corners_v, corners_t, tri_line = _parse_faces(path, txt, f_body, f_idx, v_idx, vt_idx, len(V), len(VT))
    del f_body
    n_tri = len(tri_line)
    if max_faces is not None and n_tri > max_faces:
        raise MeshError(path, f"too many faces: {n_tri} triangles, more than max_faces={max_faces}")

    # Materials: the last usemtl before each face line.
    n_missing_libs = len(degraded)
    materials = _read_mtllibs(path, libs, root, degraded)
    lib_missing = len(degraded) > n_missing_libs
    if use_idx:
        mat_of_line = np.searchsorted(np.asarray(use_idx), f_idx, side="right") - 1
    else:
        mat_of_line = np.full(len(f_idx), -1)
    mat_of_tri = mat_of_line[tri_line]
    names = ["default"] + use_names
    # Several usemtl lines may name the same material: merge them.
    uniq_names = list(dict.fromkeys(names))
    name_id = np.array([uniq_names.index(nm) for nm in names])
    mat_id = name_id[mat_of_tri + 1]

    tex_cache: dict = {}
    parts = []
    for mid in np.unique(mat_id):
        name = uniq_names[mid]
        sel = mat_id == mid
        fv = corners_v[sel]
        ft = corners_t[sel]
        mat = materials.get(name)
        if mat is None and name != "default" and not lib_missing:
            log.warning("%s: material %r is not defined in the MTL files; using the default colour", display_path(path), name)
        color = np.asarray(mat["Kd"] if mat and mat.get("Kd") is not None else DEFAULT_COLOR, dtype=np.float32)
        tex_file = mat.get("map_Kd") if mat else None
        if mat and mat.get("missing"):
            degraded.append(f"material {name!r}: {mat['missing']}")
        texture = None
        if tex_file is not None:
            texture = _read_texture(path, tex_file, tex_cache)
        if texture is not None:
            has_t = (ft >= 0).all(1)
            if has_t.any():
                parts.append(_obj_part(V, VT, colors, fv[has_t], ft[has_t], color, texture, name))
            if (~has_t).any():
                log.info(
                    "%s: %d faces of textured material %r have no vt; they use its Kd colour",
                    display_path(path), int((~has_t).sum()), name,
                )
                parts.append(_obj_part(V, VT, colors, fv[~has_t], None, color, None, name + ":no-uv"))
        else:
            parts.append(_obj_part(V, VT, colors, fv, None, color, None, name))
    return parts


def _obj_part(V, VT, colors, fv, ft, color, texture, name) -> MeshPart:
    if ft is None:
        used, inv = np.unique(fv, return_inverse=True)
        return MeshPart(
            vertices=V[used],
            faces=inv.reshape(-1, 3).astype(np.int64),
            uv=None,
            vertex_colors=None if colors is None else colors[used],
            color=color,
            texture=None,
            name=name,
        )
    nt = max(len(VT), 1)
    key = fv * nt + ft
    ukey, inv = np.unique(key, return_inverse=True)
    vi = ukey // nt
    ti = ukey % nt
    return MeshPart(
        vertices=V[vi],
        faces=inv.reshape(-1, 3).astype(np.int64),
        uv=VT[ti].astype(np.float64),
        vertex_colors=None if colors is None else colors[vi],
        color=color,
        texture=texture,
        name=name,
    )


def _parse_faces(path, txt: _ObjText, body: np.ndarray, f_idx, v_idx, vt_idx, nv, nvt):
    """Vectorised face parsing.

    ``body`` holds the face lines with their ``f`` blanked. Returns corner
    vertex indices (T, 3) int64, corner vt indices (T, 3) int64 (-1 where the
    face has none) and, per triangle, the index into ``f_idx`` of its face
    line, in file order. Polygons are fan-triangulated.
    """
    L = len(f_idx)
    k, nl_pos = _tokens_per_line(body, L)
    slash = body == ord("/")
    ns = np.bincount(np.searchsorted(nl_pos, np.flatnonzero(slash)), minlength=L)[:L]
    dbl = np.flatnonzero(slash[:-1] & slash[1:]) if len(body) > 1 else np.empty(0, np.int64)
    nd = np.bincount(np.searchsorted(nl_pos, dbl), minlength=L)[:L]
    del slash
    # Per-line format: v | v/vt | v//vn | v/vt/vn.
    fields = np.zeros(L, dtype=np.int64)
    has_t = np.zeros(L, dtype=bool)
    f2 = (ns == k) & (nd == 0)
    f3 = (ns == 2 * k) & (nd == 0)
    fields[ns == 0] = 1
    fields[f2] = 2
    fields[(ns == 2 * k) & (nd == k)] = 2  # "v//vn": two numbers per corner once slashes go
    fields[f3] = 3
    has_t[f2 | f3] = True
    ok = (fields > 0) & (k >= 3)
    if not ok.all():
        j = int(np.flatnonzero(~ok)[0])
        why = "fewer than 3 vertices" if k[j] < 3 else "inconsistent v/vt/vn format"
        raise MeshError(path, f"malformed face on line {f_idx[j] + 1}: {txt.show(f_idx[j])} ({why}; truncated file?)")
    text = body.copy()
    text[text == ord("/")] = 32
    nums = _parse_ints(text.tobytes())
    del text
    expected = k * fields
    if nums is None or len(nums) != int(expected.sum()):
        # As for v lines: line by line is the authority.
        per_line = []
        for i, kk in zip(f_idx, expected):
            x = _parse_ints(txt.line(i).split(b"#", 1)[0].strip()[1:].replace(b"/", b" "))
            if x is None or len(x) != kk:
                raise MeshError(path, f"malformed face on line {i + 1}: {txt.show(i)} (truncated file?)")
            per_line.append(x)
        log.debug("%s: face lines parsed line by line", display_path(path))
        nums = np.concatenate(per_line)
    if (nums == 0).any():
        pos = int(np.flatnonzero(nums == 0)[0])
        j = int(np.searchsorted(np.cumsum(expected), pos, side="right"))
        raise MeshError(path, f"face index out of range (0) on line {f_idx[j] + 1}: {txt.show(f_idx[j])}")
    line_start = np.concatenate([[0], np.cumsum(expected)[:-1]])
    negative = bool((nums < 0).any())
    if negative:
        nv_before = np.searchsorted(v_idx, f_idx)
        nvt_before = np.searchsorted(vt_idx, f_idx) if len(vt_idx) else np.zeros(L, np.int64)
    # One 2D gather per (corner count, format) group, then fan triangulation.
    tris_v, tris_t, tris_line = [], [], []
    for kk, ff in sorted(set(zip(k.tolist(), fields.tolist()))):
        g = np.flatnonzero((k == kk) & (fields == ff))
        block = nums[line_start[g][:, None] + np.arange(kk * ff)[None, :]].reshape(len(g), kk, ff)
        cv = block[:, :, 0]
        ht = has_t[g]
        ct = block[:, :, 1] if ff >= 2 else np.zeros((len(g), kk), np.int64)
        if negative:
            cv = np.where(cv > 0, cv - 1, nv_before[g][:, None] + cv)
            ct = np.where(ct > 0, ct - 1, nvt_before[g][:, None] + ct)
        else:
            cv = cv - 1
            ct = ct - 1
        bad = (cv < 0) | (cv >= nv)
        if bad.any():
            j = int(g[np.flatnonzero(bad.any(1))[0]])
            raise MeshError(path, f"face index out of range on line {f_idx[j] + 1}: {txt.show(f_idx[j])} ({nv} vertices)")
        bad_t = ht[:, None] & ((ct < 0) | (ct >= nvt))
        if bad_t.any():
            j = int(g[np.flatnonzero(bad_t.any(1))[0]])
            raise MeshError(path, f"texture index out of range on line {f_idx[j] + 1}: {txt.show(f_idx[j])} ({nvt} vt)")
        ct = np.where(ht[:, None], ct, -1)
        fan = np.array([[0, j, j + 1] for j in range(1, kk - 1)])  # (kk - 2, 3)
        tris_v.append(cv[:, fan].reshape(-1, 3))
        tris_t.append(ct[:, fan].reshape(-1, 3))
        tris_line.append(np.repeat(g, kk - 2))
    if len(tris_v) == 1:
        return tris_v[0], tris_t[0], tris_line[0]
    tri_line = np.concatenate(tris_line)
    order = np.argsort(tri_line, kind="stable")
    return np.concatenate(tris_v)[order], np.concatenate(tris_t)[order], tri_line[order]


def _parse_map_args(rest: str) -> str:
    """The file name of a ``map_Kd`` statement, skipping its options."""
    toks = rest.split()
    n_args = {"-blendu": 1, "-blendv": 1, "-cc": 1, "-clamp": 1, "-texres": 1, "-bm": 1, "-boost": 1,
              "-imfchan": 1, "-type": 1, "-mm": 2, "-o": 3, "-s": 3, "-t": 3}
    i = 0
    while i < len(toks) and toks[i].startswith("-") and toks[i] in n_args:
        opt = toks[i]
        i += 1
        if opt in ("-o", "-s", "-t"):
            # 1 to 3 numbers
            taken = 0
            while taken < 3 and i < len(toks) and _is_number(toks[i]):
                i += 1
                taken += 1
        else:
            i += n_args[opt]
    return " ".join(toks[i:])


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _read_mtllibs(path: Path, libs: list[str], root: Path, degraded: list) -> dict:
    """Materials of all ``mtllib`` files: name -> {"Kd": (3,) or None, "map_Kd": Path or None,
    "missing": why its texture is missing, or None}. A missing MTL file is appended to ``degraded``."""
    materials: dict = {}
    for lib in libs:
        if not lib:
            continue
        mtl = _resolve_confined(path, path.parent, lib, root, "material library", degraded)
        if mtl is None:
            continue
        try:
            text = os.fsdecode(mtl.read_bytes())
        except OSError as e:
            raise MeshError(path, f"cannot read material library {lib!r}: {_one_line(e)}") from None
        if "\x00" in text:
            raise MeshError(path, f"material library {lib!r} is binary data, not an MTL file")
        cur = None
        for ln in text.replace("\r", "\n").split("\n"):
            ln = ln.split("#", 1)[0].strip()
            if not ln:
                continue
            key, _, rest = ln.partition(" ")
            rest = rest.strip()
            if key == "newmtl":
                cur = {"Kd": None, "map_Kd": None, "map_name": None, "missing": None}
                materials[rest or "default"] = cur
            elif cur is None:
                continue
            elif key == "Kd":
                try:
                    kd = [float(x) for x in rest.split()[:3]]
                except ValueError:
                    kd = []
                if len(kd) == 1:
                    kd = kd * 3
                if len(kd) == 3 and all(np.isfinite(kd)):
                    cur["Kd"] = np.clip(np.asarray(kd, dtype=np.float32), 0.0, 1.0)
                else:
                    log.warning("%s: ignoring malformed Kd %r in %s", display_path(path), rest, display_path(mtl))
            elif key.lower() == "map_kd":
                name = _parse_map_args(rest)
                if name:
                    # Confinement is checked for every texture, used or not,
                    # before anything is opened.
                    cur["map_name"] = name
                    missing: list = []
                    cur["map_Kd"] = _resolve_confined(path, mtl.parent, name, root, "texture", missing)
                    cur["missing"] = missing[0] if missing else None
    return materials


# ----------------------------------------------------------------------------
# other formats through trimesh


def _precheck(path: Path, suffix: str, root: Path, max_faces: int | None, size: int, degraded: list) -> dict:
    """Cheap header checks before handing a file to trimesh.

    Returns the element counts the header declares (``{"vertex": n, "face": m}``
    for PLY and OFF, else empty), so that a truncated text file can be told.
    """
    counts: dict = {}
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if suffix == ".stl":
        is_ascii = head.lstrip()[:5].lower() == b"solid" and b"\x00" not in head[:512]
        if not is_ascii:
            if size < 84:
                raise MeshError(path, f"truncated binary STL ({size} bytes, header needs 84)")
            (n,) = struct.unpack("<I", head[80:84])
            if 84 + 50 * n != size:
                raise MeshError(path, f"truncated or malformed binary STL: header says {n} faces, size {size} bytes does not match")
            if n == 0:
                raise MeshError(path, "no faces")
            if max_faces is not None and n > max_faces:
                raise MeshError(path, f"too many faces: {n} triangles, more than max_faces={max_faces}")
    elif suffix == ".ply":
        end = head.find(b"end_header")
        if not head.startswith(b"ply") or end < 0:
            raise MeshError(path, "not a PLY file (no 'ply ... end_header' header)")
        for raw in head[:end].split(b"\n"):
            toks = raw.split()
            if len(toks) >= 3 and toks[0] == b"element" and toks[1] in (b"vertex", b"face"):
                try:
                    n = int(toks[2])
                except ValueError:
                    raise MeshError(path, f"malformed PLY header line {raw!r}") from None
                counts[toks[1].decode()] = n
                if toks[1] == b"face" and max_faces is not None and n > max_faces:
                    raise MeshError(path, f"too many faces: {n} faces, more than max_faces={max_faces}")
            if len(toks) >= 3 and toks[0] == b"comment" and toks[1].lower() == b"texturefile":
                name = os.fsdecode(raw.split(None, 2)[2].strip())
                if _resolve_confined(path, path.parent, name, root, "texture", degraded) is not None:
                    counts["texture"] = 1
    elif suffix == ".off":
        text = head.decode("latin-1")
        toks = [t for ln in text.split("\n") for t in ln.split("#", 1)[0].split()]
        # "OFF", "COFF", "NOFF", ...; ModelNet fuses the counts to it: "OFF490 518 0".
        m = re.fullmatch(r"([A-Z]*OFF)(\d*)", toks[0].upper()) if toks else None
        if m is None:
            raise MeshError(path, "not an OFF file (no OFF header)")
        nums = ([m.group(2)] if m.group(2) else []) + toks[1:3]
        if len(nums) >= 2:
            try:
                counts = {"vertex": int(nums[0]), "face": int(nums[1])}
            except ValueError:
                raise MeshError(path, "malformed OFF header (expected vertex, face and edge counts)") from None
            if max_faces is not None and counts["face"] > max_faces:
                raise MeshError(path, f"too many faces: {counts['face']} faces, more than max_faces={max_faces}")
    elif suffix in (".glb", ".gltf"):
        if suffix == ".glb":
            if head[:4] != b"glTF" or len(head) < 20:
                raise MeshError(path, "not a GLB file (bad magic)")
            (jlen,) = struct.unpack("<I", head[12:16])
            if 20 + jlen > size:  # (checked before reading: a huge length would allocate it)
                raise MeshError(path, f"truncated or malformed GLB file: JSON chunk of {jlen} bytes in a "
                                      f"{size}-byte file")
            with open(path, "rb") as fh:
                fh.seek(20)
                jtext = fh.read(jlen)
            if len(jtext) != jlen:
                raise MeshError(path, "truncated GLB file")
        else:
            jtext = path.read_bytes()
        try:
            doc = json.loads(jtext.decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as e:
            raise MeshError(path, f"malformed glTF JSON ({_one_line(e)})") from None
        if not isinstance(doc, dict):
            raise MeshError(path, "malformed glTF JSON (not an object)")
        _gltf_face_count(path, doc, max_faces)
        from urllib.parse import unquote

        for kind in ("buffers", "images"):
            for item in doc.get(kind, []) or []:
                uri = item.get("uri") if isinstance(item, dict) else None
                if isinstance(uri, str) and not uri.startswith("data:"):
                    if "://" in uri:
                        raise MeshError(path, f"glTF {kind[:-1]} URI {uri!r} is not a local file; refused")
                    # a missing image degrades the model (trimesh then loads it untextured);
                    # a missing buffer holds geometry: refused
                    if kind == "images":
                        _resolve_confined(path, path.parent, unquote(uri), root, "texture", degraded)
                    else:
                        _resolve_confined(path, path.parent, unquote(uri), root, "glTF buffer")
    return counts


def _gltf_face_count(path: Path, doc: dict, max_faces: int | None) -> int:
    """Triangles of a glTF scene after expanding every node instance (from the JSON, before any
    geometry is read); refused over ``max_faces`` or when the node graph has a cycle.

    Malformed parts count as nothing here (trimesh then refuses them)."""

    def items(key):
        v = doc.get(key)
        return v if isinstance(v, list) else []

    accessors, meshes, nodes = items("accessors"), items("meshes"), items("nodes")

    def count(i):
        a = accessors[i] if isinstance(i, int) and 0 <= i < len(accessors) else None
        c = a.get("count") if isinstance(a, dict) else None
        return c if isinstance(c, int) and c > 0 else 0

    def mesh_faces(m):
        mesh = meshes[m] if isinstance(m, int) and 0 <= m < len(meshes) else None
        prims = mesh.get("primitives") if isinstance(mesh, dict) else None
        total = 0
        for p in prims if isinstance(prims, list) else []:
            if not isinstance(p, dict):
                continue
            attrs = p.get("attributes") if isinstance(p.get("attributes"), dict) else {}
            n = count(p["indices"]) if "indices" in p else count(attrs.get("POSITION"))
            mode = p.get("mode", 4)
            total += n // 3 if mode == 4 else max(n - 2, 0) if mode in (5, 6) else 0
        return total

    memo: dict[int, int] = {}
    active: set[int] = set()

    def node_faces(i, depth=0):
        if not isinstance(i, int) or not 0 <= i < len(nodes) or not isinstance(nodes[i], dict):
            return 0
        if i in memo:
            return memo[i]
        if i in active or depth > 512:
            raise MeshError(path, "glTF node graph has a cycle (or is nested over 512 deep)")
        active.add(i)
        nd = nodes[i]
        total = mesh_faces(nd.get("mesh")) if "mesh" in nd else 0
        kids = nd.get("children")
        for c in kids if isinstance(kids, list) else []:
            total += node_faces(c, depth + 1)
        active.discard(i)
        memo[i] = total
        return total

    scenes = items("scenes")
    roots = []
    for sc in scenes:
        if isinstance(sc, dict) and isinstance(sc.get("nodes"), list):
            roots += sc["nodes"]
    if not scenes:
        roots = list(range(len(nodes)))
    total = sum(node_faces(r) for r in roots)
    if max_faces is not None and total > max_faces:
        raise MeshError(path, f"too many faces: {total} triangles after expanding instances, more than "
                              f"max_faces={max_faces} (raise it with {limits.FACES.env})")
    return total


def _load_with_trimesh(path: Path, suffix: str, root: Path, max_faces: int | None, size: int,
                       degraded: list) -> list[MeshPart]:
    counts = _precheck(path, suffix, root, max_faces, size, degraded)
    import trimesh

    from PIL import Image

    pil_cap = Image.MAX_IMAGE_PIXELS
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # trimesh only opens textures (their header); they are decoded in _part_from_trimesh,
            # after the pixel cap of datagen.limits is checked, so PIL's own check is off here
            Image.MAX_IMAGE_PIXELS = None
            if suffix in (".glb", ".gltf"):
                scene = trimesh.load_scene(str(path), file_type=suffix[1:])
            else:
                scene = trimesh.load_mesh(str(path), file_type=suffix[1:], process=False)
    except MeshError:
        raise
    except RecursionError:
        raise MeshError(path, f"cannot read {suffix[1:].upper()} file: nesting too deep") from None
    except Exception as e:
        what = suffix[1:].upper()
        if suffix == ".ply" and "length" in str(e):
            raise MeshError(path, f"truncated or malformed binary PLY file ({_one_line(e)})") from None
        if isinstance(e, IndexError) or "outside the range" in str(e):
            # trimesh indexes per-vertex data with the faces before it checks them
            raise MeshError(path, f"face index out of range in {what} file ({_one_line(e)})") from None
        raise MeshError(path, f"cannot read {what} file: {_one_line(e)}") from None
    finally:
        Image.MAX_IMAGE_PIXELS = pil_cap

    parts: list[MeshPart] = []
    if isinstance(scene, trimesh.Scene):
        total = 0
        for node in scene.graph.nodes_geometry:
            transform, geom_name = scene.graph[node]
            geom = scene.geometry.get(geom_name)
            if not isinstance(geom, trimesh.Trimesh):
                continue
            total += len(geom.faces)  # an instance is expanded only once the total is known to fit
            if max_faces is not None and total > max_faces:
                raise MeshError(path, f"too many faces: more than {total} triangles after expanding instances, "
                                      f"more than max_faces={max_faces} (raise it with {limits.FACES.env})")
            parts.append(_part_from_trimesh(path, geom, str(node), np.asarray(transform, dtype=np.float64)))
    elif isinstance(scene, trimesh.Trimesh):
        # a PLY's texture is its TextureFile; without one trimesh makes up a grey 2 x 2 image
        own_texture = suffix != ".ply" or "texture" in counts
        parts.append(_part_from_trimesh(path, scene, path.stem, None, own_texture))
    else:
        raise MeshError(path, f"no triangle mesh in file (got {type(scene).__name__})")
    parts = [p for p in parts if len(p.faces)]
    if not parts:
        raise MeshError(path, "no faces")
    # trimesh reads a cut-off text PLY or OFF without complaint: compare with the header
    if counts and isinstance(scene, trimesh.Trimesh):
        nv, nf = len(scene.vertices), len(scene.faces)
        if nv < counts.get("vertex", 0) or nf < counts.get("face", 0):
            raise MeshError(path, f"truncated {suffix[1:].upper()} file: the header declares {counts.get('vertex')} "
                                  f"vertices and {counts.get('face')} faces, the file holds {nv} and {nf}")
    return parts


def _part_from_trimesh(path: Path, tm, name: str, transform, own_texture: bool = True) -> MeshPart:
    v = np.asarray(tm.vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(path, f"part {name!r}: vertices have shape {v.shape}, expected (n, 3)")
    if transform is not None and (transform.shape != (4, 4) or not np.isfinite(transform).all()):
        raise MeshError(path, f"part {name!r}: node transform is not a finite 4 x 4 matrix")
    f = np.asarray(tm.faces, dtype=np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise MeshError(path, f"face index out of range (indices {f.min()}..{f.max()}, {len(v)} vertices)")
    if transform is not None and not np.allclose(transform, np.eye(4)):
        v = v @ transform[:3, :3].T + transform[:3, 3]
        if np.linalg.det(transform[:3, :3]) < 0:
            f = f[:, [0, 2, 1]]
    uv = None
    texture = None
    vcolors = None
    color = np.array(DEFAULT_COLOR, dtype=np.float32)
    visual = tm.visual
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        mat = getattr(visual, "material", None)
        name = getattr(mat, "name", None) or name
        img = getattr(mat, "baseColorTexture", None)
        if img is None:
            img = getattr(mat, "image", None)
        factor = getattr(mat, "baseColorFactor", None)
        if factor is None:
            factor = getattr(mat, "diffuse", None)
        if factor is not None and own_texture:  # (a PLY has no colour of its own beside its texture)
            factor = np.asarray(factor, dtype=np.float64).reshape(-1)[:3]
            factor = factor / 255.0 if factor.max() > 1.0 else factor
            color = factor.astype(np.float32)
        if visual.uv is not None and img is not None and own_texture and len(visual.uv) == len(v):
            with _as_mesh_error(path, f"texture of material {name!r}"):
                limits.check_pixels(getattr(img, "width", 0), getattr(img, "height", 0), path, "texture")
                texture = _pil_to_rgb(img)
            # glTF multiplies the texture by baseColorFactor.
            if getattr(mat, "baseColorFactor", None) is not None and not np.allclose(color, 1.0):
                texture = np.clip(texture * color[None, None, :] + 0.5, 0, 255).astype(np.uint8)
            uv = np.asarray(visual.uv, dtype=np.float64)[:, :2]
    elif kind == "vertex":
        vc = np.asarray(visual.vertex_colors)
        if vc.shape[0] == len(v):
            vcolors = (vc[:, :3].astype(np.float32) / 255.0).astype(np.float32)
    elif kind == "face":
        fc = np.asarray(visual.face_colors)[:, :3].astype(np.float32) / 255.0
        # One vertex per corner so each face keeps its own colour.
        v = v[f].reshape(-1, 3)
        vcolors = np.repeat(fc, 3, axis=0).astype(np.float32)
        f = np.arange(len(v), dtype=np.int64).reshape(-1, 3)
    return MeshPart(vertices=v, faces=f, uv=uv, vertex_colors=vcolors, color=color, texture=texture, name=str(name))
