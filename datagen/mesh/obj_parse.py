"""The vectorised number parsing of OBJ ``v``, ``vt`` and ``f`` lines.

Each kind of line is parsed as one block of text by numpy; where the token
counts disagree with the values parsed, a line-by-line pass decides (it names
a bad line, or its values are used).
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from .errors import MeshError, display_path

log = logging.getLogger(__package__)


def _parse_numbers(text: bytes, dtype):
    """Whitespace-separated numbers of ``dtype`` (float64 or int64), or None if any token is not one."""
    if not text.strip():
        return np.empty(0, dtype=dtype)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return np.fromstring(text, dtype=dtype, sep=" ")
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
    vals = _parse_numbers(body.tobytes(), np.float64)
    need = 3 if kind == "v" else 1
    if vals is None or len(vals) != int(k.sum()) or (k < need).any():
        # The vectorised pass disagrees: parse line by line, which is the authority
        # (a bad line is named; otherwise its values are used).
        per_line = []
        for i in idx:
            toks = txt.line(i).split(b"#", 1)[0].split(None, 1)
            x = _parse_numbers(toks[1] if len(toks) > 1 else b"", np.float64)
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


def _parse_faces(path, txt: _ObjText, body: np.ndarray, f_idx, v_idx, vt_idx, nv, nvt):
    """Vectorised face parsing.

    ``body`` holds the face lines with their ``f`` blanked. Returns corner
    vertex indices (T, 3) int64, corner vt indices (T, 3) int64 (-1 where the
    face has none) and, per triangle, the index into ``f_idx`` of its face
    line, in file order. Polygons are fan-triangulated.
    """
    L = len(f_idx)
    k, fields, has_t = _face_formats(path, txt, body, f_idx)
    nums, expected = _face_numbers(path, txt, body, f_idx, k, fields)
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


def _face_formats(path, txt: _ObjText, body: np.ndarray, f_idx):
    """Per face line: corners, numbers per corner (``v`` 1, ``v/vt`` 2, ``v//vn`` 2,
    ``v/vt/vn`` 3) and whether it has ``vt``; a line of fewer than 3 corners or mixed
    formats is refused."""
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
    return k, fields, has_t


def _face_numbers(path, txt: _ObjText, body: np.ndarray, f_idx, k, fields):
    """All the numbers of the face lines (slashes as blanks) and how many each line holds;
    an index 0 is refused."""
    text = body.copy()
    text[text == ord("/")] = 32
    nums = _parse_numbers(text.tobytes(), np.int64)
    del text
    expected = k * fields
    if nums is None or len(nums) != int(expected.sum()):
        # As for v lines: line by line is the authority.
        per_line = []
        for i, kk in zip(f_idx, expected):
            x = _parse_numbers(txt.line(i).split(b"#", 1)[0].strip()[1:].replace(b"/", b" "), np.int64)
            if x is None or len(x) != kk:
                raise MeshError(path, f"malformed face on line {i + 1}: {txt.show(i)} (truncated file?)")
            per_line.append(x)
        log.debug("%s: face lines parsed line by line", display_path(path))
        nums = np.concatenate(per_line)
    if (nums == 0).any():
        pos = int(np.flatnonzero(nums == 0)[0])
        j = int(np.searchsorted(np.cumsum(expected), pos, side="right"))
        raise MeshError(path, f"face index out of range (0) on line {f_idx[j] + 1}: {txt.show(f_idx[j])}")
    return nums, expected
