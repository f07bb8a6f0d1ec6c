"""Cheap header checks of PLY, OFF, STL, GLB and glTF files before trimesh reads any geometry:
the format's magic, the declared counts against the face cap, and the confinement of every file
a glTF or PLY names."""

from __future__ import annotations

import json
import os
import re
import struct
from pathlib import Path
from urllib.parse import unquote

from common import limits

from .confine import _resolve_confined
from .errors import MeshError, _one_line


def _precheck(path: Path, suffix: str, root: Path, max_faces: int | None, size: int, degraded: list) -> dict:
    """Cheap header checks before handing a file to trimesh.

    Returns the element counts the header declares (``{"vertex": n, "face": m}``
    for PLY and OFF, else empty), so that a truncated text file can be told.
    """
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if suffix == ".stl":
        _stl_header(path, head, size, max_faces)
    elif suffix == ".ply":
        return _ply_header(path, head, root, max_faces, degraded)
    elif suffix == ".off":
        return _off_header(path, head, max_faces)
    elif suffix in (".glb", ".gltf"):
        _gltf_header(path, suffix, head, size, root, max_faces, degraded)
    return {}


def _stl_header(path: Path, head: bytes, size: int, max_faces: int | None) -> None:
    """A binary STL's face count must match its size (and the cap)."""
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


def _ply_header(path: Path, head: bytes, root: Path, max_faces: int | None, degraded: list) -> dict:
    """The PLY header's vertex and face counts, and ``"texture": 1`` when its TextureFile is there."""
    counts: dict = {}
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
    return counts


def _off_header(path: Path, head: bytes, max_faces: int | None) -> dict:
    """The OFF header's vertex and face counts (empty when it has none)."""
    counts: dict = {}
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
    return counts


def _gltf_header(path: Path, suffix: str, head: bytes, size: int, root: Path, max_faces: int | None,
                 degraded: list) -> None:
    """The glTF JSON: its face count after instancing, and every buffer and image it names
    must be a local file inside ``root`` (a missing image degrades, a missing buffer refuses)."""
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
