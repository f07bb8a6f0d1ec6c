"""Area-weighted surface sampling with colours and normals, and the bilinear texture lookup.

The compiled kernels (numba, optional) are module-level functions with ``cache=True``, so
that every process finds them in the on-disk cache (see :mod:`common.projection`); each
gives the numpy path's result bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .meshdata import Mesh

from .errors import MeshError

try:  # optional compiled texture lookup
    import numba as _numba
except Exception:  # pragma: no cover - exercised where numba is absent
    _numba = None

if _numba is not None:

    @_numba.njit(cache=True, nogil=True)
    def _texel_nb(image, u, v, out, i):  # pragma: no cover - compiled
        """:func:`sample_texture`'s numpy steps for one uv, written to ``out[i]``: the float64
        pixel position (0 for a non-finite uv), floor, the float32 fractions, the wrap (what
        either branch of the numpy path gives) and the float32 blend of the four texels."""
        h, w = image.shape[0], image.shape[1]
        x = u * w - 0.5
        y = (1.0 - v) * h - 0.5
        if not (np.isfinite(x) and np.isfinite(y)):
            x, y = 0.0, 0.0
        x0f = np.floor(x)
        y0f = np.floor(y)
        fx = np.float32(x - x0f)
        fy = np.float32(y - y0f)
        x0 = np.int64(x0f)
        if x0 < 0 or x0 >= w:
            x0 %= w
        y0 = np.int64(y0f)
        if y0 < 0 or y0 >= h:
            y0 %= h
        x1 = x0 + 1
        if x1 == w:
            x1 = 0
        y1 = y0 + 1
        if y1 == h:
            y1 = 0
        for ch in range(3):
            c00 = np.float32(image[y0, x0, ch])
            c10 = np.float32(image[y0, x1, ch])
            c01 = np.float32(image[y1, x0, ch])
            c11 = np.float32(image[y1, x1, ch])
            top = c00 + fx * (c10 - c00)
            bot = c01 + fx * (c11 - c01)
            val = (top + fy * (bot - top)) * np.float32(1.0 / 255.0)
            out[i, ch] = min(max(val, np.float32(0.0)), np.float32(1.0))

    @_numba.njit(cache=True, nogil=True)
    def _texture_nb(image, uv, out):  # pragma: no cover - compiled
        """:func:`sample_texture`'s compiled path: every uv row, reading the image in place."""
        for i in range(uv.shape[0]):
            _texel_nb(image, uv[i, 0], uv[i, 1], out, i)
else:  # pragma: no cover
    _texel_nb = _texture_nb = None


if _numba is not None:

    @_numba.njit(cache=True, nogil=True)
    def _interp_nb(base, d1, d2, w1, w2, idx, out):  # pragma: no cover - compiled
        for i in range(len(idx)):
            k = idx[i]
            for j in range(base.shape[1]):
                out[i, j] = (base[k, j] + d1[k, j] * w1[i, 0]) + d2[k, j] * w2[i, 0]
else:  # pragma: no cover
    _interp_nb = None


if _numba is not None:

    @_numba.njit(cache=True, nogil=True)
    def _surface_nb(fo, r, a, e1, e2, normal, c0, c1, c2, r1, r2, pos, nrm, col):  # pragma: no cover - compiled
        """One pass of :func:`sample_surface`'s numpy steps per point: the barycentric flip of
        ``r`` into ``r1``, ``r2``, then position (float64), normal and colour (float32, the
        weights cast first), each in :func:`_interp`'s order of operations."""
        for i in range(len(fo)):
            k = fo[i]
            w1, w2 = r[i, 0], r[i, 1]
            if w1 + w2 > 1.0:
                w1, w2 = 1.0 - w1, 1.0 - w2
            r1[i, 0], r2[i, 0] = w1, w2
            f1, f2 = np.float32(w1), np.float32(w2)
            for j in range(3):
                pos[i, j] = (a[k, j] + e1[k, j] * w1) + e2[k, j] * w2
                nrm[i, j] = normal[k, j]
                col[i, j] = (c0[k, j] + c1[k, j] * f1) + c2[k, j] * f2

    @_numba.njit(cache=True, nogil=True)
    def _texture_rows_nb(image, rows, local, r1, r2, ua, ub, uc, out):  # pragma: no cover - compiled
        """:func:`sample_texture` (:func:`_texel_nb`) of the uv interpolated per sample, written to
        ``out[rows]``: the same float64 and float32 steps per point, without the arrays between."""
        for q in range(len(rows)):
            i, k = rows[q], local[q]
            w1, w2 = r1[i, 0], r2[i, 0]
            u = (ua[k, 0] + ub[k, 0] * w1) + uc[k, 0] * w2
            v = (ua[k, 1] + ub[k, 1] * w1) + uc[k, 1] * w2
            _texel_nb(image, u, v, out, i)
else:  # pragma: no cover
    _surface_nb = _texture_rows_nb = None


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


def _check_image(image) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] < 3 or image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"image must be (h, w, 3), got shape {image.shape}")
    return image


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
    image = _check_image(image)
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv must be (n, 2), got shape {uv.shape}")
    if backend == "auto" and _texture_nb is not None:
        out = np.empty((len(uv), 3), np.float32)
        _texture_nb(image, uv, out)
        return out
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


def sample_surface(mesh: Mesh, n: int, seed_or_rng=0, backend: str = "auto"):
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
        backend: "auto" (one compiled pass per point, and one per textured part, when numba
            is available) or "numpy" (the same steps as array operations); both give the same
            bits (tested).

    Returns:
        positions (n, 3) float64 object frame, colors (n, 3) float32 in [0, 1],
        normals (n, 3) float64 unit geometric normals of the sampled faces
        (right-hand rule on the face's vertex order).
    """
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    rng = seed_or_rng if isinstance(seed_or_rng, np.random.Generator) else np.random.default_rng(seed_or_rng)
    faces = _face_table(mesh)
    total = faces.area2.sum()
    if not np.isfinite(total) or total <= 0:
        raise MeshError(mesh.source, "zero total surface area")
    if n == 0:
        return np.empty((0, 3)), np.empty((0, 3), np.float32), np.empty((0, 3))
    # Exactly n i.i.d. categorical draws: multinomial counts per face (samples
    # sorted by face), then a random order. Output row q holds sorted sample
    # perm[q]; sorted sample i sits in output row inv[i].
    counts = rng.multinomial(n, faces.area2 / total)
    fi_sorted = np.repeat(np.arange(len(faces.area2)), counts)
    perm = rng.permutation(n)
    fo = np.take(fi_sorted, perm)
    r = rng.random((n, 2))
    compiled = backend == "auto" and _surface_nb is not None
    if compiled:
        r1, r2 = np.empty((n, 1)), np.empty((n, 1))
        positions, normals, colors = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3), np.float32)
        _surface_nb(fo, r, faces.a, faces.e1, faces.e2, faces.normal, faces.c0, faces.c1, faces.c2,
                    r1, r2, positions, normals, colors)
    else:
        flip = (r[:, 0] + r[:, 1]) > 1.0
        np.subtract(1.0, r, out=r, where=flip[:, None])
        r1 = np.ascontiguousarray(r[:, 0:1])
        r2 = np.ascontiguousarray(r[:, 1:2])
        positions = _interp(faces.a, faces.e1, faces.e2, r1, r2, fo, backend)
        normals = np.take(faces.normal, fo, axis=0)
        colors = _interp(faces.c0, faces.c1, faces.c2, r1.astype(np.float32), r2.astype(np.float32), fo, backend)
    if faces.textured:
        _texture_colours(colors, faces.textured, counts, perm, fi_sorted, r1, r2, compiled, backend)
    np.clip(colors, 0.0, 1.0, out=colors)
    return positions, colors, normals


class _FaceTable(NamedTuple):
    """Per face, over all parts in order: first corner, edges, unit normal, twice the area
    and the colour at the corners as a base and two deltas (zeros for textured parts)."""

    a: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray
    area2: np.ndarray
    c0: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    textured: list  # (first face, face count, part, faces) of each part with a texture and uv


def _face_table(mesh: Mesh) -> _FaceTable:
    acc: dict[str, list] = {k: [] for k in ("a", "e1", "e2", "normal", "area2", "c0", "c1", "c2")}
    textured = []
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
        acc["a"].append(a)
        acc["e1"].append(e1)
        acc["e2"].append(e2)
        acc["normal"].append(unit)
        acc["area2"].append(area2)
        if p.texture is not None and p.uv is not None:
            textured.append((n_face, m, p, f))
            base = d1 = d2 = np.zeros((m, 3), dtype=np.float32)
        elif p.vertex_colors is not None:
            vc = np.asarray(p.vertex_colors, dtype=np.float32)
            base = np.take(vc, f[:, 0], axis=0)
            d1 = np.take(vc, f[:, 1], axis=0) - base
            d2 = np.take(vc, f[:, 2], axis=0) - base
        else:
            base = np.broadcast_to(np.asarray(p.color, dtype=np.float32)[:3], (m, 3))
            d1 = d2 = np.zeros((m, 3), dtype=np.float32)
        acc["c0"].append(base)
        acc["c1"].append(d1)
        acc["c2"].append(d2)
        n_face += m
    if not acc["area2"]:
        raise MeshError(mesh.source, "mesh has no faces")
    # (each list is let go once joined, so that at most one field is held twice)
    joined = {k: np.concatenate(acc.pop(k)) for k in list(acc)}
    return _FaceTable(**joined, textured=textured)


def _texture_colours(colors, textured, counts, perm, fi_sorted, r1, r2, compiled=False, backend="auto") -> None:
    """Overwrite the rows of ``colors`` sampled on textured parts with their texture's colour at
    the interpolated uv (``compiled``: :func:`_texture_rows_nb`, else :func:`sample_texture`)."""
    n = len(perm)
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
        if compiled:
            if uv.ndim != 2 or uv.shape[1] != 2:
                raise ValueError(f"uv must be (n, 2), got shape {uv.shape}")
            _texture_rows_nb(_check_image(p.texture), rows, local, r1, r2, ua, ub, uc, colors)
            continue
        uvs = _interp(ua, ub, uc, np.take(r1, rows, axis=0), np.take(r2, rows, axis=0), local, backend)
        colors[rows] = sample_texture(p.texture, uvs, backend)


def sample_points(mesh: Mesh, n: int = 100_000, seed=0) -> np.ndarray:
    """(n, 6) float32: xyz (object frame) then rgb in [0, 1], from :func:`sample_surface`."""
    pos, col, _ = sample_surface(mesh, n, seed)
    out = np.empty((len(pos), 6), dtype=np.float32)
    out[:, :3] = pos
    out[:, 3:] = col
    return out
