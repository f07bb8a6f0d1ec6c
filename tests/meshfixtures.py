"""Mesh files with known contents, and a corpus of bad inputs.

Plain functions (no pytest) so that tests and benchmarks can share them.

The textured box (:func:`write_textured_obj`)
---------------------------------------------
An axis-aligned cube of edge ``size`` centred on ``center`` with two materials:

* ``textured``: ``map_Kd texture.png``, a ``texture_size`` square PNG made of
  four flat quadrants (:data:`QUADRANT_COLORS`): top-left red, top-right green,
  bottom-left blue, bottom-right yellow (image rows; row 0 is the top, which is
  v = 1 in OBJ terms). So in UV space: u < 0.5, v > 0.5 red; u > 0.5, v > 0.5
  green; u < 0.5, v < 0.5 blue; u > 0.5, v < 0.5 yellow
  (:func:`texture_color_at`).
  - The +z face (z = center_z + size/2) is one quad with uv = (x', y') where
    x', y' in [0, 1] run along +x and +y. Seen from +z with y up (a camera on
    the +z axis looking at the origin) the texture appears upright: the
    face's upper-left quarter (x < cx, y > cy) is red, upper-right green,
    lower-left blue, lower-right yellow.
  - The +x face (x = center_x + size/2) maps only the inside of the green
    quadrant (u, v in [0.6, 0.9]): it is plain green.
* ``plain``: ``Kd`` = :data:`PLAIN_KD`, no texture: the other four faces
  (-z, -x, +y, -y).

Faces are wound counter-clockwise seen from outside (outward normals).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

#: Quadrant colours of the box texture, uint8 RGB.
QUADRANT_COLORS = {
    "red": (255, 0, 0),
    "green": (0, 255, 0),
    "blue": (0, 0, 255),
    "yellow": (255, 255, 0),
}
#: Kd of the untextured material of the textured box.
PLAIN_KD = (0.2, 0.6, 0.9)
#: Vertex colours of the PLY/GLB tetrahedron, one per vertex, uint8 RGB.
TETRA_COLORS = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]], dtype=np.uint8)
TETRA_VERTICES = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)

_CUBE_CORNERS = np.array(
    [[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)], dtype=np.float64
)  # index = 4 * (z > 0) + 2 * (y > 0) + (x > 0)
# Each face as a CCW quad seen from outside, corners in the order (u, v) =
# (0, 0), (1, 0), (1, 1), (0, 1) for the face's own image orientation.
_CUBE_QUADS = {
    "+z": [4, 5, 7, 6],
    "-z": [1, 0, 2, 3],
    "+x": [5, 1, 3, 7],
    "-x": [0, 4, 6, 2],
    "+y": [6, 7, 3, 2],
    "-y": [0, 1, 5, 4],
}


def texture_color_at(u: float, v: float) -> tuple[int, int, int]:
    """Colour of the box texture at (u, v) (OBJ convention, in [0, 1), away from the quadrant borders)."""
    u = u % 1.0
    v = v % 1.0
    if v >= 0.5:
        return QUADRANT_COLORS["red"] if u < 0.5 else QUADRANT_COLORS["green"]
    return QUADRANT_COLORS["blue"] if u < 0.5 else QUADRANT_COLORS["yellow"]


def quadrant_texture(size: int = 64) -> np.ndarray:
    """(size, size, 3) uint8 image: top-left red, top-right green, bottom-left blue, bottom-right yellow."""
    h = size // 2
    img = np.zeros((size, size, 3), dtype=np.uint8)
    img[:h, :h] = QUADRANT_COLORS["red"]
    img[:h, h:] = QUADRANT_COLORS["green"]
    img[h:, :h] = QUADRANT_COLORS["blue"]
    img[h:, h:] = QUADRANT_COLORS["yellow"]
    return img


def write_png(path, image: np.ndarray) -> Path:
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(path)
    return path


def _fmt(x: float) -> str:
    return repr(float(x))


def write_textured_obj(
    folder,
    name: str = "model",
    *,
    size: float = 1.0,
    center=(0.0, 0.0, 0.0),
    texture_size: int = 64,
    shapenet_layout: bool = False,
) -> Path:
    """Write the textured box (see the module docstring) and return the OBJ path.

    ``shapenet_layout=True`` mimics ShapeNetCore v2: ``folder/models/<name>.obj``
    and ``.mtl``, the texture in ``folder/images/texture0.png`` referenced as
    ``../images/texture0.png`` (load with ``root=folder``).
    """
    folder = Path(folder)
    if shapenet_layout:
        model_dir = folder / "models"
        tex_rel = "../images/texture0.png"
        tex_path = folder / "images" / "texture0.png"
    else:
        model_dir = folder
        tex_rel = "texture.png"
        tex_path = folder / "texture.png"
    model_dir.mkdir(parents=True, exist_ok=True)
    write_png(tex_path, quadrant_texture(texture_size))
    (model_dir / f"{name}.mtl").write_text(
        "# two materials\n"
        "newmtl textured\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\n"
        f"map_Kd {tex_rel}\n\n"
        f"newmtl plain\nKd {PLAIN_KD[0]} {PLAIN_KD[1]} {PLAIN_KD[2]}\n"
    )
    v = _CUBE_CORNERS * size + np.asarray(center, dtype=np.float64)
    lines = [f"mtllib {name}.mtl", "o box"]
    lines += [f"v {_fmt(a)} {_fmt(b)} {_fmt(c)}" for a, b, c in v]
    # vt 1-4: the full texture; vt 5-8: inside the green quadrant.
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1"]
    lines += ["vt 0.6 0.6", "vt 0.9 0.6", "vt 0.9 0.9", "vt 0.6 0.9"]
    lines += ["vn 0 0 1"]  # a normal index in some faces, to exercise v/vt/vn
    q = _CUBE_QUADS
    lines += ["g front", "usemtl textured"]
    a, b, c, d = (i + 1 for i in q["+z"])
    lines.append(f"f {a}/1/1 {b}/2/1 {c}/3/1 {d}/4/1")  # one quad
    lines += ["g right"]
    a, b, c, d = (i + 1 for i in q["+x"])
    lines += [f"f {a}/5 {b}/6 {c}/7", f"f {a}/5 {c}/7 {d}/8"]
    lines += ["g rest", "usemtl plain"]
    for key in ("-z", "-x", "+y", "-y"):
        a, b, c, d = (i + 1 for i in q[key])
        lines += [f"f {a} {b} {c}", f"f {a}//1 {c}//1 {d}//1"]
    path = model_dir / f"{name}.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_lines(folder, filename: str, lines: list[str]) -> Path:
    """``lines`` as a text file ``folder/filename`` (the folder made if absent); returns the path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / filename
    path.write_text("\n".join(lines) + "\n")
    return path


def write_box_obj(folder, name: str = "box", *, size: float = 1.0, center=(0.0, 0.0, 0.0)) -> Path:
    """An untextured cube (12 triangles, no MTL) of edge ``size`` at ``center``; returns the path."""
    v = _CUBE_CORNERS * size + np.asarray(center, dtype=np.float64)
    lines = [f"v {_fmt(a)} {_fmt(b)} {_fmt(c)}" for a, b, c in v]
    for quad in _CUBE_QUADS.values():
        a, b, c, d = (i + 1 for i in quad)
        lines += [f"f {a} {b} {c}", f"f {a} {c} {d}"]
    return _write_lines(folder, f"{name}.obj", lines)


def write_good_corpus(folder) -> dict[str, dict]:
    """Good meshes far from the origin and of extreme scale.

    Returns {path: {"center": (3,), "size": edge}} for cubes that must load
    and normalise to a centred unit-diagonal box.
    """
    folder = Path(folder)
    cases = {
        "far": ((1e6, -2e6, 3e6), 1.0),
        "tiny": ((0.0, 0.0, 0.0), 1e-6),
        "tiny_far": ((1.0, 2.0, 3.0), 1e-6),
        "huge": ((5e6, 0.0, -5e6), 1e6),
        "unit": ((0.25, -0.5, 0.125), 1.0),
    }
    out = {}
    for name, (center, size) in cases.items():
        p = write_box_obj(folder, name, size=size, center=center)
        out[str(p)] = {"center": np.asarray(center, dtype=np.float64), "size": float(size)}
    return out


def write_colored_ply(folder, name: str = "tetra") -> Path:
    """ASCII PLY of the tetrahedron with per-vertex colours :data:`TETRA_COLORS`."""
    lines = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(TETRA_VERTICES)}",
        "property float x",
        "property float y",
        "property float z",
        "property uchar red",
        "property uchar green",
        "property uchar blue",
        f"element face {len(TETRA_FACES)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    for p, c in zip(TETRA_VERTICES, TETRA_COLORS):
        lines.append(f"{p[0]} {p[1]} {p[2]} {c[0]} {c[1]} {c[2]}")
    for f in TETRA_FACES:
        lines.append(f"3 {f[0]} {f[1]} {f[2]}")
    return _write_lines(folder, f"{name}.ply", lines)


def write_off(folder, name: str = "tetra") -> Path:
    """OFF file of the tetrahedron (no colours)."""
    lines = ["OFF", f"{len(TETRA_VERTICES)} {len(TETRA_FACES)} 0"]
    lines += [f"{p[0]} {p[1]} {p[2]}" for p in TETRA_VERTICES]
    lines += [f"3 {f[0]} {f[1]} {f[2]}" for f in TETRA_FACES]
    return _write_lines(folder, f"{name}.off", lines)


def write_stl(folder, name: str = "tetra") -> Path:
    """Binary STL of the tetrahedron, written by hand (80-byte header, count, 50 bytes per face)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = bytearray(b"binary stl test fixture".ljust(80, b" "))
    out += struct.pack("<I", len(TETRA_FACES))
    for f in TETRA_FACES:
        a, b, c = TETRA_VERTICES[f]
        n = np.cross(b - a, c - a)
        n = n / np.linalg.norm(n)
        out += struct.pack("<12fH", *n, *a, *b, *c, 0)
    path = folder / f"{name}.stl"
    path.write_bytes(bytes(out))
    return path


def quad_glb_transform() -> np.ndarray:
    """The node transform used by :func:`write_textured_glb`: scale 2, then translate (1, 2, 3)."""
    T = np.eye(4)
    T[:3, :3] *= 2.0
    T[:3, 3] = (1.0, 2.0, 3.0)
    return T


def write_textured_glb(folder, name: str = "quad", *, texture_size: int = 64) -> Path:
    """GLB with one textured unit quad in the z = 0 plane (x, y in [0, 1], uv = (x, y)),
    the quadrant texture, and a node transform :func:`quad_glb_transform`;
    plus a second node: the tetrahedron with vertex colours, untransformed."""
    import trimesh
    from PIL import Image

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = v[:, :2].copy()
    mat = trimesh.visual.material.PBRMaterial(
        name="quadmat", baseColorTexture=Image.fromarray(quadrant_texture(texture_size))
    )
    quad = trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=uv, material=mat), process=False)
    tetra = trimesh.Trimesh(
        TETRA_VERTICES,
        TETRA_FACES,
        vertex_colors=np.concatenate([TETRA_COLORS, np.full((4, 1), 255, np.uint8)], 1),
        process=False,
    )
    scene = trimesh.Scene()
    scene.add_geometry(quad, node_name="quad", geom_name="quad", transform=quad_glb_transform())
    scene.add_geometry(tetra, node_name="tetra", geom_name="tetra")
    path = folder / f"{name}.glb"
    path.write_bytes(scene.export(file_type="glb"))
    return path


def write_textured_gltf(folder, name: str = "model") -> Path:
    """The scene of :func:`write_textured_glb` as a text glTF with external
    ``.bin`` buffers (texture embedded in a buffer view); returns the ``.gltf`` path."""
    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    glb = write_textured_glb(folder / "_glb", name)
    files = trimesh.load_scene(str(glb)).export(file_type="gltf")
    for fname, data in files.items():
        target = folder / (f"{name}.gltf" if fname.endswith(".gltf") else fname)
        target.write_bytes(data)
    return folder / f"{name}.gltf"


def write_huge_obj(folder, n_faces: int = 5_000_000, name: str = "huge") -> Path:
    """An OBJ with ``n_faces`` triangles, written in well under a second.

    A 3 x 3 grid of 9 vertices and its 8 triangles, the face block repeated
    (duplicate faces; it only has to be big). About 8 bytes per face: ~40 MB
    at the default 5,000,000 faces.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    g = np.stack(np.meshgrid(np.arange(3.0), np.arange(3.0), indexing="ij"), -1).reshape(-1, 2)
    head = "".join(f"v {x:g} {y:g} 0\n" for x, y in g).encode()
    tris = []
    for i in range(2):
        for j in range(2):
            a, b, c, d = 3 * i + j + 1, 3 * (i + 1) + j + 1, 3 * (i + 1) + j + 2, 3 * i + j + 2
            tris += [f"f {a} {b} {c}\n", f"f {a} {c} {d}\n"]
    block = "".join(tris).encode()  # 8 faces
    reps, rest = divmod(n_faces, 8)
    path = folder / f"{name}.obj"
    with open(path, "wb") as fh:
        fh.write(head)
        chunk = block * min(reps, 1 << 16)
        done = 0
        while done < reps:
            k = min(reps - done, 1 << 16)
            fh.write(chunk if k == (1 << 16) else block * k)
            done += k
        fh.write("".join(tris[:rest]).encode())
    return path


def _write_obj_mtl(folder: Path, obj_lines: list[str], mtl_lines: list[str], name: str = "model") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.mtl").write_text("\n".join(mtl_lines) + "\n")
    path = folder / f"{name}.obj"
    path.write_text("\n".join([f"mtllib {name}.mtl"] + obj_lines) + "\n")
    return path


_QUAD_UV = ["v 0 0 0", "v 1 0 0", "v 1 1 0", "v 0 1 0", "vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1",
            "usemtl m", "f 1/1 2/2 3/3 4/4"]


def write_bad_corpus(folder) -> dict[str, str]:
    """Write bad mesh files; return {path: keyword the MeshError message must contain}.

    Paths are str (``os.fsdecode``; the non-UTF-8 name holds a surrogate
    escape). Also writes ``folder/secret.png``, a valid image that the
    ``outside`` models point at through ``../../secret.png`` and a symlink:
    it must never be opened.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, str] = {}

    def obj(name: str, text: str, keyword: str):
        p = folder / name
        p.write_text(text)
        out[str(p)] = keyword

    (folder / "empty.obj").write_bytes(b"")
    out[str(folder / "empty.obj")] = "empty"
    obj("truncated.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3", "malformed")
    obj("truncated_vertex.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0", "malformed")
    rng = np.random.default_rng(1234)
    (folder / "garbage.obj").write_bytes(rng.bytes(4096))
    out[str(folder / "garbage.obj")] = "binary"
    obj("nan.obj", "v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n", "non-finite")
    obj("inf.obj", "v 0 0 0\nv 1 0 0\nv 0 inf 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n", "non-finite")
    obj(
        "zero_area.obj",
        "v 0 0 0\nv 1 1 1\nv 2 2 2\nv 3 3 3\nf 1 2 3\nf 2 3 4\nf 1 1 2\nf 4 4 4\n",
        "area",
    )
    obj("degenerate_single.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "area")
    obj("no_faces.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces")
    obj("out_of_range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "out of range")
    obj("negative_out_of_range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", "out of range")
    obj("only_comments.obj", "# nothing here\n\n", "no faces")

    write_png(folder / "secret.png", quadrant_texture(8))
    p = _write_obj_mtl(folder / "outside" / "model", _QUAD_UV, ["newmtl m", "map_Kd ../../secret.png"])
    out[str(p)] = "outside"
    p = _write_obj_mtl(folder / "outside_abs", _QUAD_UV, ["newmtl m", f"map_Kd {(folder / 'secret.png').resolve()}"])
    out[str(p)] = "outside"
    link_dir = folder / "outside_symlink"
    link_dir.mkdir(parents=True, exist_ok=True)
    try:
        os.symlink(folder.resolve() / "secret.png", link_dir / "texture.png")
    except (OSError, NotImplementedError):
        pass
    else:
        p = _write_obj_mtl(link_dir, _QUAD_UV, ["newmtl m", "map_Kd texture.png"])
        out[str(p)] = "outside"
    p = _write_obj_mtl(folder / "outside_mtl" / "model", _QUAD_UV, [])
    p.write_text("mtllib ../../secret.mtl\n" + "\n".join(_QUAD_UV) + "\n")
    (folder / "secret.mtl").write_text("newmtl m\nKd 1 0 0\n")
    out[str(p)] = "outside"

    import json

    for kind in ("buffer", "image"):
        g = write_textured_gltf(folder / f"outside_gltf_{kind}" / "model")
        doc = json.loads(g.read_text())
        if kind == "buffer":
            doc["buffers"][0]["uri"] = "../../secret.png"
        else:
            doc["images"][0] = {"uri": "../../secret.png"}
        g.write_text(json.dumps(doc))
        out[str(g)] = "outside"

    p = _write_obj_mtl(folder / "not_image", _QUAD_UV, ["newmtl m", "map_Kd texture.png"])
    (p.parent / "texture.png").write_text("this is not a PNG\n")
    out[str(p)] = "image"
    p = _write_obj_mtl(folder / "truncated_image", _QUAD_UV, ["newmtl m", "map_Kd texture.png"])
    png = (write_png(p.parent / "full.png", quadrant_texture(64))).read_bytes()
    (p.parent / "texture.png").write_bytes(png[: len(png) // 2])
    out[str(p)] = "image"

    (folder / "garbage.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n" + rng.bytes(64))
    out[str(folder / "garbage.ply")] = "PLY"
    (folder / "random.ply").write_bytes(rng.bytes(512))
    out[str(folder / "random.ply")] = "PLY"
    stl = write_stl(folder / "stl_tmp", "t").read_bytes()
    (folder / "truncated.stl").write_bytes(stl[:-20])
    out[str(folder / "truncated.stl")] = "truncated"
    (folder / "random.glb").write_bytes(rng.bytes(256))
    out[str(folder / "random.glb")] = "GLB"
    ply = _tetra_ply(binary=True)
    (folder / "truncated_binary.ply").write_bytes(ply[:-7])
    out[str(folder / "truncated_binary.ply")] = "truncated"
    text = _tetra_ply(binary=False).decode()
    (folder / "truncated_ascii.ply").write_text(text[: text.rindex("3 ", 0, len(text) - 1)])
    out[str(folder / "truncated_ascii.ply")] = "truncated"
    (folder / "out_of_range.ply").write_text(text.replace("\n3 1 2 3", "\n3 1 2 7"))
    out[str(folder / "out_of_range.ply")] = "out of range"
    off = write_off(folder / "off_tmp", "t").read_text()
    (folder / "out_of_range.off").write_text(off.replace("\n3 1 2 3", "\n3 1 2 9"))
    out[str(folder / "out_of_range.off")] = "out of range"
    (folder / "truncated.off").write_text(off[: off.rindex("3 ")])
    out[str(folder / "truncated.off")] = "truncated"
    (folder / "empty.ply").write_bytes(b"")
    out[str(folder / "empty.ply")] = "empty"
    g = write_textured_gltf(folder / "missing_gltf_buffer" / "model")
    next(g.parent.glob("*.bin")).unlink()
    out[str(g)] = "missing glTF buffer"
    (folder / "mesh.xyz").write_text("1 2 3\n")
    out[str(folder / "mesh.xyz")] = "unsupported"

    # A non-UTF-8 file name (with no faces inside, so it must fail and be named).
    try:
        bname = os.path.join(os.fsencode(folder), b"caf\xe9.obj")
        with open(bname, "wb") as fh:
            fh.write(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n")
        out[os.fsdecode(bname)] = "no faces"
    except (OSError, UnicodeError):
        pass
    return out


def _tetra_ply(binary: bool) -> bytes:
    """The coloured tetrahedron as PLY bytes (trimesh's writer; faces ``3 a b c`` in ASCII)."""
    import trimesh

    rgba = np.concatenate([TETRA_COLORS, np.full((4, 1), 255, np.uint8)], 1)
    tm = trimesh.Trimesh(TETRA_VERTICES, TETRA_FACES, vertex_colors=rgba, process=False)
    return tm.export(file_type="ply", encoding="binary" if binary else "ascii")


def write_missing_material_corpus(folder) -> dict[str, dict]:
    """Models whose MTL file or texture image is missing (they load degraded).

    Returns {path: {"missing": the missing file's name, "color": the colour
    the model's only part must take}}: the MTL's ``Kd`` when only the texture
    is missing, else the neutral grey of ``datagen.mesh.meshdata.DEFAULT_COLOR``.
    """
    folder = Path(folder)
    out: dict[str, dict] = {}
    p = _write_obj_mtl(folder / "missing_texture", _QUAD_UV, ["newmtl m", "Kd 0.1 0.2 0.3", "map_Kd nothere.png"])
    out[str(p)] = {"missing": "nothere.png", "color": (0.1, 0.2, 0.3)}
    p = _write_obj_mtl(folder / "missing_texture_no_kd", _QUAD_UV, ["newmtl m", "map_Kd gone.jpg"])
    out[str(p)] = {"missing": "gone.jpg", "color": (0.7, 0.7, 0.7)}
    p = folder / "missing_mtl" / "model.obj"
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("mtllib gone.mtl\n" + "\n".join(_QUAD_UV) + "\n")
    out[str(p)] = {"missing": "gone.mtl", "color": (0.7, 0.7, 0.7)}
    return out


#: Valid OBJ files that trimesh loads too: name -> (text, triangles). Each stresses
#: one thing the parser must take (module ``tests/datagen/test_mesh.py`` compares
#: them with trimesh).
_TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
VALID_OBJS: dict[str, tuple[str, int]] = {
    # MeshLab: a vn line before each v line, v with colours, f v//vn, no final newline
    "meshlab": ("####\n# OBJ File Generated by Meshlab\n####\n# Vertices: 4\n"
                "vn 0 0 -1\nv 0 0 0 0.752941 0.2 0.1\nvn 0 0 -1\nv 1 0 0 0.752941 0.2 0.1\n"
                "vn 0 0 -1\nv 0 1 0 0.752941 0.2 0.1\nvn 0 0 -1\nv 0 0 1 0.752941 0.2 0.1\n"
                "# 4 vertices, 0 vertices normals\n\nf 1//1 3//3 2//2\nf 1//1 2//2 4//4\n"
                "# 2 faces, 0 coords texture\n\n# End of File", 2),
    "vertex_colours": ("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\nv 0 0 1 1 1 1\nf 1 2 3\nf 1 2 4", 2),
    "vertex_colours_0_255": ("v 0 0 0 255 0 0\nv 1 0 0 0 255 0\nv 0 1 0 0 0 255\nf 1 2 3\n", 1),
    "vt_vn_interleaved": ("vt 0 0\nv 0 0 0\nvn 0 0 1\nvt 1 0\nv 1 0 0\nvt 0 1\nvn 0 0 1\nv 0 1 0\n"
                          "f 1/1/1 2/2/2 3/3/1\nv 0 0 1\nvt 1 1\nf 1/1/1 2/2/1 4/4/2\n", 2),
    "negative_indices": (_TRI + "f -4 -3 -2\nf 1 -3 -1\n", 2),
    "usemtl_without_mtllib": (_TRI + "usemtl red\nf 1 2 3\nusemtl blue\nf 1 2 4\n", 2),
    "quads_and_polygons": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 1.5 0\nv 0.5 0.5 1\n"
                           "f 1 2 3 4\nf 4 3 5\nf 1 2 6\nf 1 2 3 5 4\n", 7),
    "comments_blank_crlf_tabs": ("# a comment\r\n\r\nv\t0 0 0\r\nv 1\t0 0 # trailing\r\n"
                                 "  v 0 1 0\r\nv 0 0 1\r\n\r\nf 1 2 3\r\nf\t1 2 4\r\n", 2),
    "o_g_s_lines": ("o thing\ng part1\ns 1\n" + _TRI + "f 1 2 3\ng part2\ns off\nf 1 2 4\n", 2),
}


def write_valid_objs(folder) -> dict[str, int]:
    """Write :data:`VALID_OBJS` plus a model with three materials and two textures;
    return {path: triangles}."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, (text, n) in VALID_OBJS.items():
        p = folder / f"{name}.obj"
        p.write_bytes(text.encode())
        out[str(p)] = n
    write_png(folder / "red.png", np.full((4, 4, 3), (255, 0, 0), np.uint8))
    write_png(folder / "blue.png", np.full((4, 4, 3), (0, 0, 255), np.uint8))
    (folder / "multi.mtl").write_text("newmtl a\nmap_Kd red.png\nnewmtl b\nmap_Kd blue.png\nnewmtl c\nKd 0 1 0\n")
    (folder / "multi.obj").write_text(
        "mtllib multi.mtl\n" + _TRI + "vt 0.5 0.5\nusemtl a\nf 1/1 2/1 3/1\nusemtl b\nf 1/1 2/1 4/1\n"
        "usemtl c\nf 1 3 4\nusemtl a\nf 2/1 3/1 4/1\n")
    out[str(folder / "multi.obj")] = 4
    return out


def make_grid_mesh(n_faces: int = 100_000, *, textured: bool = True, seed: int = 0):
    """In-memory benchmark mesh: a bumpy square grid of about ``n_faces`` triangles,
    split in two parts: the left half textured (uv = xy, quadrant texture), the
    right half with vertex colours."""
    from datagen.mesh.meshdata import Mesh, MeshPart

    side = max(2, int(round(np.sqrt(n_faces / 2))))
    parts = []
    rng = np.random.default_rng(seed)
    for half in (0, 1):
        xs = np.linspace(0.5 * half, 0.5 * half + 0.5, side // 2 + 1)
        ys = np.linspace(0, 1, side + 1)
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        Z = 0.05 * np.sin(7 * X) * np.cos(5 * Y)
        v = np.stack([X, Y, Z], -1).reshape(-1, 3)
        nx, ny = X.shape
        i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
        a = (i * ny + j).ravel()
        b = a + ny
        f = np.concatenate([np.stack([a, b, b + 1], 1), np.stack([a, b + 1, a + 1], 1)])
        if half == 0 and textured:
            parts.append(MeshPart(vertices=v, faces=f, uv=v[:, :2].copy(), texture=quadrant_texture(256), name="tex"))
        else:
            parts.append(MeshPart(vertices=v, faces=f, vertex_colors=rng.random((len(v), 3)).astype(np.float32), name="vc"))
    return Mesh(parts=parts, source="grid")
