"""The OBJ reader: the file's lines by kind, its materials (``usemtl``, ``mtllib``) and one
:class:`~datagen.mesh.meshdata.MeshPart` per material; the numbers go through :mod:`.obj_parse`."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .meshdata import DEFAULT_COLOR, MeshPart

from .errors import MeshError, _one_line, display_path
from .materials import _read_mtllibs, _read_texture
from .obj_parse import _ObjText, _parse_faces, _parse_rows

log = logging.getLogger(__package__)

#: Files larger than this are streamed once to count face lines before parsing.
_PRECOUNT_BYTES = 32 * 1024 * 1024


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


class _ObjLines(NamedTuple):
    """Where each kind of line of an OBJ file is."""

    key: np.ndarray  # per line, the byte where its keyword starts
    is_v: np.ndarray  # per line: a ``v`` / ``vt`` / ``f`` line
    is_vt: np.ndarray
    is_f: np.ndarray
    v_idx: np.ndarray  # the line numbers (0-based) of each kind
    vt_idx: np.ndarray
    f_idx: np.ndarray
    use_idx: list  # line numbers of ``usemtl`` lines, and the names they use
    use_names: list
    libs: list  # the ``mtllib`` file names


def _load_obj(path: Path, root: Path, max_faces: int | None, size: int, degraded: list) -> list[MeshPart]:
    data = _read_obj_bytes(path, max_faces, size)
    txt = _ObjText(data)
    lines = _classify_lines(path, txt, data)
    v_body, vt_body, f_body = _line_bodies(data, txt, lines)
    V, colors, VT = _vertices(path, txt, v_body, vt_body, lines)
    del v_body, vt_body
    corners_v, corners_t, tri_line = _parse_faces(
        path, txt, f_body, lines.f_idx, lines.v_idx, lines.vt_idx, len(V), len(VT)
    )
    del f_body
    n_tri = len(tri_line)
    if max_faces is not None and n_tri > max_faces:
        raise MeshError(path, f"too many faces: {n_tri} triangles, more than max_faces={max_faces}")
    return _material_parts(path, root, lines, V, VT, colors, corners_v, corners_t, tri_line, degraded)


def _read_obj_bytes(path: Path, max_faces: int | None, size: int) -> bytes:
    """The file's bytes with line ends, continuation lines and blanks made uniform
    (``\\n`` ends, single-byte spaces); a large file's face lines are counted first."""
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
    return data


def _classify_lines(path: Path, txt: _ObjText, data: bytes) -> _ObjLines:
    """The kind of every line by its keyword; refuses a file with neither vertices nor faces."""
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
    return _ObjLines(key, is_v, is_vt, is_f, v_idx, vt_idx, f_idx, use_idx, use_names, libs)


def _line_bodies(data: bytes, txt: _ObjText, lines: _ObjLines):
    """The bytes of the ``v``, ``vt`` and ``f`` lines, each kind as one block (``\\n``-ended
    lines) with the keywords and inline comments blanked, for numpy's text parser."""
    work = np.frombuffer(data, dtype=np.uint8).copy()
    kind = np.zeros(len(txt.starts), dtype=np.uint8)
    kind[lines.is_v] = 1
    kind[lines.is_vt] = 2
    kind[lines.is_f] = 3
    for sel, width in ((lines.is_v, 1), (lines.is_vt, 2), (lines.is_f, 1)):
        ks = lines.key[sel]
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
    vt_body = work[per_byte == 2] if len(lines.vt_idx) else None
    return work[per_byte == 1], vt_body, work[per_byte == 3]


def _vertices(path: Path, txt: _ObjText, v_body, vt_body, lines: _ObjLines):
    """Vertices (n, 3) float64, their colours ((n, 3) float32 in [0, 1] from ``v x y z r g b``
    lines, or None) and the texture coordinates (t, 2) float64."""
    V = _parse_rows(path, txt, v_body, lines.v_idx, "v", 3)
    if len(lines.f_idx) == 0:
        raise MeshError(path, f"no faces ({len(lines.v_idx)} vertices, no face lines)")
    if len(lines.v_idx) == 0:
        raise MeshError(path, "no vertices")
    colors = None
    if V.shape[1] == 6:
        colors = V[:, 3:6].astype(np.float32)
        if colors.max() > 1.0:
            colors = colors / 255.0
    V = np.ascontiguousarray(V[:, :3])
    VT = _parse_rows(path, txt, vt_body, lines.vt_idx, "vt", 2)[:, :2] if len(lines.vt_idx) else np.empty((0, 2))
    return V, colors, VT


def _material_of_triangles(lines: _ObjLines, tri_line: np.ndarray):
    """Per triangle, the index of its material (the last ``usemtl`` before its face line) in
    the list of material names (``"default"`` first; a name used twice is one material)."""
    if lines.use_idx:
        mat_of_line = np.searchsorted(np.asarray(lines.use_idx), lines.f_idx, side="right") - 1
    else:
        mat_of_line = np.full(len(lines.f_idx), -1)
    mat_of_tri = mat_of_line[tri_line]
    names = ["default"] + lines.use_names
    # Several usemtl lines may name the same material: merge them.
    uniq_names = list(dict.fromkeys(names))
    name_id = np.array([uniq_names.index(nm) for nm in names])
    return name_id[mat_of_tri + 1], uniq_names


def _material_parts(path: Path, root: Path, lines: _ObjLines, V, VT, colors, corners_v, corners_t, tri_line,
                    degraded: list) -> list[MeshPart]:
    """One part per material (a textured material's faces without ``vt`` make a part of their
    own, in its ``Kd`` colour); missing material files are appended to ``degraded``."""
    n_missing_libs = len(degraded)
    materials = _read_mtllibs(path, lines.libs, root, degraded)
    lib_missing = len(degraded) > n_missing_libs
    mat_id, uniq_names = _material_of_triangles(lines, tri_line)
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
