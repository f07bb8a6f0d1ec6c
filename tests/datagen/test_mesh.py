"""Tests of datagen.mesh: loading every format, normalisation, sampling, bad inputs."""

from __future__ import annotations

import logging
import os
import pickle
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from datagen import mesh as M
from datagen.mesh import MeshError, display_path, load_mesh, normalise, prepare_mesh, sample_points, sample_surface, sample_texture
from datagen.mesh.meshdata import Mesh, MeshPart
from tests import meshfixtures as mf


def _part(mesh: Mesh, name: str) -> MeshPart:
    found = [p for p in mesh.parts if p.name == name]
    assert len(found) == 1, [p.name for p in mesh.parts]
    return found[0]


def _rgb(c) -> np.ndarray:
    return np.asarray(c, dtype=np.float32) / 255.0


def _triangles(mesh: Mesh) -> np.ndarray:
    """(T, 3, 3) corner positions over all parts."""
    return np.concatenate([p.vertices[p.faces] for p in mesh.parts])


def _area(mesh: Mesh) -> float:
    t = _triangles(mesh)
    return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())


# ---------------------------------------------------------------------------
# formats


def test_textured_obj_materials(tmp_path):
    mesh = load_mesh(mf.write_textured_obj(tmp_path))
    assert sorted(p.name for p in mesh.parts) == ["plain", "textured"]
    tex = _part(mesh, "textured")
    plain = _part(mesh, "plain")
    np.testing.assert_array_equal(tex.texture, mf.quadrant_texture(64))
    assert tex.uv is not None and tex.uv.shape == (len(tex.vertices), 2)
    assert len(tex.faces) == 4  # the +z quad (2 triangles) and the +x face
    assert plain.texture is None and plain.uv is None
    np.testing.assert_allclose(plain.color, mf.PLAIN_KD, atol=1e-7)
    assert len(plain.faces) == 8
    assert mesh.n_faces == 12
    assert _area(mesh) == pytest.approx(6.0)
    for p in mesh.parts:
        assert p.vertices.dtype == np.float64 and p.faces.dtype == np.int64


def test_obj_keeps_each_material_texture(tmp_path):
    mf.write_png(tmp_path / "a.png", np.full((4, 4, 3), (200, 10, 10), np.uint8))
    mf.write_png(tmp_path / "b.png", np.full((8, 2, 3), (10, 10, 200), np.uint8))
    (tmp_path / "m.mtl").write_text("newmtl A\nmap_Kd -s 1 1 1 a.png\nnewmtl B\nKd 0.5 0.5 0.5\nmap_Kd b.png\n")
    (tmp_path / "m.obj").write_text(
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "usemtl A\nf 1/1 2/2 3/3 4/4\nusemtl B\nf 2/1 5/2 6/3 3/4\n"
    )
    mesh = load_mesh(tmp_path / "m.obj")
    a, b = _part(mesh, "A"), _part(mesh, "B")
    assert a.texture.shape == (4, 4, 3) and b.texture.shape == (8, 2, 3)
    assert (a.texture == (200, 10, 10)).all() and (b.texture == (10, 10, 200)).all()
    pos, col, _ = sample_surface(mesh, 2000, 0)
    left = pos[:, 0] < 1.0
    np.testing.assert_allclose(col[left], np.broadcast_to(_rgb((200, 10, 10)), col[left].shape), atol=1e-6)
    np.testing.assert_allclose(col[~left], np.broadcast_to(_rgb((10, 10, 200)), col[~left].shape), atol=1e-6)


def test_shapenet_v2_layout_needs_root(tmp_path):
    obj = mf.write_textured_obj(tmp_path / "02958343" / "abc", "model_normalized", shapenet_layout=True)
    with pytest.raises(MeshError, match="outside"):
        load_mesh(obj)  # default root is models/, the texture is in ../images
    mesh = load_mesh(obj, root=tmp_path / "02958343" / "abc")
    np.testing.assert_array_equal(_part(mesh, "textured").texture, mf.quadrant_texture(64))


def test_ply_vertex_colours(tmp_path):
    mesh = load_mesh(mf.write_colored_ply(tmp_path))
    (part,) = mesh.parts
    assert part.vertex_colors is not None and part.texture is None
    order = np.lexsort(part.vertices.T)
    ref = np.lexsort(mf.TETRA_VERTICES.T)
    np.testing.assert_allclose(part.vertices[order], mf.TETRA_VERTICES[ref])
    np.testing.assert_allclose(part.vertex_colors[order], mf.TETRA_COLORS[ref] / 255.0, atol=1e-6)
    _check_tetra_colours(mesh)


def _check_tetra_colours(mesh, offset=np.zeros(3)):
    """Barycentric vertex colours over a tetrahedron's faces equal the affine map that
    takes each tetra vertex to its colour: c(p) = c0 + x (c1 - c0) + y (c2 - c0) + z (c3 - c0)."""
    pos, col, _ = sample_surface(mesh, 5000, 1)
    c = mf.TETRA_COLORS / 255.0
    x, y, z = (pos - offset).T
    expect = c[0] + x[:, None] * (c[1] - c[0]) + y[:, None] * (c[2] - c[0]) + z[:, None] * (c[3] - c[0])
    np.testing.assert_allclose(col, expect, atol=1e-5)


def test_off_and_stl(tmp_path):
    area = _area(Mesh([MeshPart(mf.TETRA_VERTICES, mf.TETRA_FACES)]))
    for path in (mf.write_off(tmp_path), mf.write_stl(tmp_path)):
        mesh = load_mesh(path)
        assert mesh.n_faces == 4, path
        assert _area(mesh) == pytest.approx(area), path
        np.testing.assert_allclose(mesh.bounds(), [[0, 0, 0], [1, 1, 1]], atol=1e-6)


@pytest.mark.parametrize("writer", [mf.write_textured_glb, mf.write_textured_gltf])
def test_glb_gltf_texture_vertex_colours_and_transform(tmp_path, writer):
    mesh = load_mesh(writer(tmp_path))
    quad = _part(mesh, "quadmat")
    tetra = _part(mesh, "tetra")
    np.testing.assert_array_equal(quad.texture, mf.quadrant_texture(64))
    # The node transform (scale 2, then +(1, 2, 3)) is applied to the quad only.
    T = mf.quad_glb_transform()
    np.testing.assert_allclose(quad.vertices.min(0), T[:3, 3], atol=1e-6)
    np.testing.assert_allclose(quad.vertices.max(0), T[:3, 3] + [2, 2, 0], atol=1e-6)
    np.testing.assert_allclose(tetra.vertices.min(0), 0, atol=1e-6)
    # uv = the quad's own (x, y): colours come from the right quadrant.
    pos, col, nrm = sample_surface(Mesh([quad]), 4000, 2)
    u = (pos[:, 0] - 1.0) / 2.0
    v = (pos[:, 1] - 2.0) / 2.0
    inner = _away_from_borders(u, v, 64)
    expect = np.array([_rgb(mf.texture_color_at(a, b)) for a, b in zip(u[inner], v[inner])])
    np.testing.assert_allclose(col[inner], expect, atol=1e-6)
    np.testing.assert_allclose(np.abs(nrm[:, 2]), 1.0)
    _check_tetra_colours(Mesh([tetra]))


def _away_from_borders(u, v, size, margin=1.5):
    """Points more than ``margin`` texels from quadrant borders and texture edges (no blending)."""
    d = margin / size
    ok = np.ones(len(u), bool)
    for t in (u, v):
        t = t % 1.0
        ok &= (np.abs(t - 0.5) > d) & (t > d) & (t < 1 - d)
    return ok


def test_sampled_colours_on_textured_box(tmp_path):
    mesh = load_mesh(mf.write_textured_obj(tmp_path))
    pos, col, nrm = sample_surface(mesh, 20000, 3)
    front = np.isclose(pos[:, 2], 0.5) & (nrm[:, 2] > 0.99)
    right = np.isclose(pos[:, 0], 0.5) & (nrm[:, 0] > 0.99)
    rest = ~(front | right)
    assert front.sum() > 2000 and right.sum() > 2000 and rest.sum() > 10000
    # +z face: uv = (x + 0.5, y + 0.5), upper-left red, upper-right green, ...
    u, v = pos[front, 0] + 0.5, pos[front, 1] + 0.5
    inner = _away_from_borders(u, v, 64)
    assert inner.sum() > 1500
    expect = np.array([_rgb(mf.texture_color_at(a, b)) for a, b in zip(u[inner], v[inner])])
    np.testing.assert_allclose(col[front][inner], expect, atol=1e-6)
    seen = {tuple(c) for c in (expect * 255).round().astype(int)}
    assert seen == set(mf.QUADRANT_COLORS.values())
    upper_left = inner & (u < 0.45) & (v > 0.55)
    np.testing.assert_allclose(col[front][upper_left], np.broadcast_to(_rgb((255, 0, 0)), (upper_left.sum(), 3)), atol=1e-6)
    # +x face: inside the green quadrant.
    np.testing.assert_allclose(col[right], np.broadcast_to(_rgb((0, 255, 0)), (right.sum(), 3)), atol=1e-6)
    # The other faces: the plain Kd.
    np.testing.assert_allclose(col[rest], np.broadcast_to(mf.PLAIN_KD, (rest.sum(), 3)), atol=1e-6)


def test_jpeg_texture(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((16, 16, 3), (30, 140, 220), np.uint8)).save(tmp_path / "t.jpg", quality=95)
    (tmp_path / "m.mtl").write_text("newmtl m\nmap_Kd T.JPG\n")  # case differs from the file
    (tmp_path / "m.obj").write_text("mtllib m.mtl\n" + "\n".join(mf._QUAD_UV) + "\n")
    mesh = load_mesh(tmp_path / "m.obj")
    _, col, _ = sample_surface(mesh, 500, 0)
    np.testing.assert_allclose(col, np.broadcast_to(_rgb((30, 140, 220)), col.shape), atol=4 / 255)


# ---------------------------------------------------------------------------
# the OBJ parser against a slow reference


def _reference_obj(text: str):
    """Line-by-line OBJ reader: (T, 3, 3) triangle positions, (T, 3, 2) uv (nan if none), material per triangle."""
    vs, vts, tris, uvs, mats = [], [], [], [], []
    mat = "default"
    for line in text.splitlines():
        tok = line.split("#")[0].split()
        if not tok:
            continue
        if tok[0] == "v":
            vs.append([float(x) for x in tok[1:4]])
        elif tok[0] == "vt":
            vts.append([float(x) for x in tok[1:3]])
        elif tok[0] == "usemtl":
            mat = tok[1]
        elif tok[0] == "f":
            corners = []
            for c in tok[1:]:
                fields = c.split("/")
                vi = int(fields[0])
                vi = vi - 1 if vi > 0 else len(vs) + vi
                ti = None
                if len(fields) > 1 and fields[1]:
                    ti = int(fields[1])
                    ti = ti - 1 if ti > 0 else len(vts) + ti
                corners.append((vi, ti))
            for j in range(1, len(corners) - 1):
                tri = [corners[0], corners[j], corners[j + 1]]
                tris.append([vs[i] for i, _ in tri])
                uvs.append([vts[t] if t is not None else [np.nan, np.nan] for _, t in tri])
                mats.append(mat)
    return np.array(tris), np.array(uvs), mats


def _random_obj(rng, n_groups=12):
    lines = ["# random test model", "mtllib m.mtl"]
    nv = nvt = 0
    for g in range(n_groups):
        lines.append(f"g group{g}")
        k = int(rng.integers(4, 12))
        for _ in range(k):
            lines.append("v " + " ".join(repr(float(x)) for x in rng.normal(size=3)))
        nv += k
        for _ in range(int(rng.integers(3, 8))):
            lines.append("vt " + " ".join(repr(float(x)) for x in rng.random(2)))
            nvt += 1
        lines.append(f"usemtl mat{int(rng.integers(0, 3))}")
        for _ in range(int(rng.integers(1, 6))):
            n = int(rng.integers(3, 7))
            vi = rng.choice(nv, size=n, replace=False)
            ti = rng.integers(0, nvt, size=n)
            fmt = int(rng.integers(0, 4))
            neg = rng.random() < 0.3
            def idx(i, total):
                return str(i - total) if neg else str(i + 1)
            if fmt == 0:
                toks = [idx(a, nv) for a in vi]
            elif fmt == 1:
                toks = [f"{idx(a, nv)}/{idx(b, nvt)}" for a, b in zip(vi, ti)]
            elif fmt == 2:
                toks = [f"{idx(a, nv)}//1" for a in vi]
            else:
                toks = [f"{idx(a, nv)}/{idx(b, nvt)}/1" for a, b in zip(vi, ti)]
            sep = "\t" if rng.random() < 0.2 else " "
            lead = "  " if rng.random() < 0.1 else ""
            tail = "  # comment" if rng.random() < 0.1 else ""
            lines.append(lead + "f" + sep + sep.join(toks) + tail)
    lines.append("vn 0 0 1")
    lines.append("vt 0.5 0.5")  # a vt no face uses
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("seed", range(6))
def test_obj_parser_matches_reference(tmp_path, seed):
    rng = np.random.default_rng(seed)
    text = _random_obj(rng)
    mf.write_png(tmp_path / "t.png", mf.quadrant_texture(8))
    (tmp_path / "m.mtl").write_text("newmtl mat0\nmap_Kd t.png\nnewmtl mat1\nKd 1 0 0\nnewmtl mat2\nKd 0 1 0\n")
    crlf = seed % 2 == 1
    (tmp_path / "m.obj").write_bytes(text.replace("\n", "\r\n" if crlf else "\n").encode())
    mesh = load_mesh(tmp_path / "m.obj", max_faces=10_000)
    ref_pos, ref_uv, ref_mat = _reference_obj(text)
    area2 = np.linalg.norm(np.cross(ref_pos[:, 1] - ref_pos[:, 0], ref_pos[:, 2] - ref_pos[:, 0]), axis=1)
    keep = area2 > 0
    # Group reference triangles by the part they must land in.
    expected = {}
    for t, u, m in zip(ref_pos[keep], ref_uv[keep], np.array(ref_mat)[keep]):
        name = m
        if m == "mat0" and np.isnan(u).any():
            name = "mat0:no-uv"
        expected.setdefault(name, []).append((t, u))
    assert sorted(expected) == sorted(p.name for p in mesh.parts)
    for p in mesh.parts:
        got = p.vertices[p.faces]
        exp = np.array([t for t, _ in expected[p.name]])
        assert got.shape == exp.shape, p.name
        np.testing.assert_array_equal(got, exp)  # same order, exact floats
        if p.name == "mat0":
            np.testing.assert_array_equal(p.uv[p.faces], np.array([u for _, u in expected[p.name]]))
            assert p.texture is not None
        else:
            assert p.uv is None and p.texture is None


def test_obj_vertex_colours_and_negative_indices(tmp_path):
    (tmp_path / "c.obj").write_text(
        "v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\nv 0 0 1 1 1 1\n"
        "f -4 -2 -3\nf -4 -3 -1\nf 1 4 3\nf 2 3 4\n"
    )
    mesh = load_mesh(tmp_path / "c.obj")
    assert mesh.n_faces == 4
    _check_tetra_colours(mesh)


def test_degenerate_faces_dropped_and_logged(tmp_path, caplog):
    (tmp_path / "d.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nf 1 2 3 4\nf 1 2 5\nf 1 1 3\n")
    with caplog.at_level(logging.INFO, logger="datagen.mesh"):
        mesh = load_mesh(tmp_path / "d.obj")
    assert mesh.n_faces == 2
    assert mesh.n_vertices == 4  # the unused vertex 5 is gone
    assert "dropped 2 degenerate" in caplog.text


def test_non_utf8_file_name_loads(tmp_path):
    bname = os.path.join(os.fsencode(tmp_path), b"caf\xe9-good.obj")
    try:
        with open(bname, "wb") as fh:
            fh.write(mf.write_box_obj(tmp_path).read_bytes())
    except OSError:
        pytest.skip("file system refuses non-UTF-8 names")
    for path in (bname, os.fsdecode(bname), Path(os.fsdecode(bname))):
        mesh = load_mesh(path)
        assert mesh.n_faces == 12
    assert "caf\\xe9-good.obj" in display_path(mesh.source)


# ---------------------------------------------------------------------------
# normalise


def _check_normalised(mesh, tol=1e-9):
    b = mesh.bounds()
    diag = np.linalg.norm(b[1] - b[0])
    assert abs(diag - 1.0) < tol, diag
    assert np.abs(b[0] + b[1]).max() < tol, b


def test_normalise_good_corpus(tmp_path):
    cases = mf.write_good_corpus(tmp_path)
    assert {"far", "tiny", "tiny_far", "huge"} <= {Path(p).stem for p in cases}
    corners = mf._CUBE_CORNERS / np.sqrt(3.0)  # a cube normalised: edge 1 / sqrt(3)
    for path, info in cases.items():
        raw = load_mesh(path)
        np.testing.assert_allclose(raw.bounds().mean(0), info["center"], rtol=1e-12, atol=1e-12 * info["size"])
        mesh = prepare_mesh(path)
        _check_normalised(mesh)
        (part,) = mesh.parts
        # Every vertex is where it must be, to 1e-9 of the unit box.
        got = part.vertices[np.lexsort(part.vertices.T)]
        exp = corners[np.lexsort(corners.T)]
        np.testing.assert_allclose(got, exp, rtol=0, atol=1e-9, err_msg=path)


def test_normalise_in_memory_extremes():
    rng = np.random.default_rng(0)
    base = rng.normal(size=(50, 3))
    faces = np.array([[i, i + 1, i + 2] for i in range(48)])
    for scale, shift in [(1e-6, 0.0), (1e6, 0.0), (1.0, 1e6), (1e-6, 1.0), (1e3, -1e6)]:
        v = base * scale + shift
        mesh = normalise(Mesh([MeshPart(v, faces)], source="mem"))
        _check_normalised(mesh)
        lo, hi = v.min(0), v.max(0)
        exp = (base * scale + shift - (lo + hi) / 2) / np.linalg.norm(hi - lo)
        np.testing.assert_allclose(mesh.parts[0].vertices, exp, atol=1e-12)


def test_normalise_uses_only_vertices_faces_use_and_all_parts():
    a = MeshPart(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [100, 100, 100.0]]), np.array([[0, 1, 2]]))
    b = MeshPart(np.array([[0, 0, 1.0], [1, 0, 1], [0, 1, 1]]), np.array([[0, 1, 2]]))
    mesh = normalise(Mesh([a, b], source="mem"))
    _check_normalised(mesh)
    np.testing.assert_allclose(mesh.parts[1].vertices[0], np.array([-0.5, -0.5, 0.5]) / np.sqrt(3))
    assert a.vertices[0, 0] == 0  # the input is not modified


def test_prepare_textured_box(tmp_path):
    mesh = prepare_mesh(mf.write_textured_obj(tmp_path, size=3.0, center=(10, -4, 2)))
    _check_normalised(mesh)
    assert len(mesh.parts) == 2


# ---------------------------------------------------------------------------
# sampling


def test_compiled_texture_lookup_and_interpolation_equal_numpy():
    pytest.importorskip("numba")
    from datagen import mesh as meshlib

    rng = np.random.default_rng(0)
    for shape in [(64, 48, 3), (5, 7, 4)]:
        img = rng.integers(0, 256, shape).astype(np.uint8)
        uv = rng.uniform(-1.5, 2.5, (20_000, 2))
        uv[:3] = np.nan
        np.testing.assert_array_equal(sample_texture(img, uv), sample_texture(img, uv, backend="numpy"))
    for dt in (np.float64, np.float32):
        base, d1, d2 = (rng.normal(size=(300, 3)).astype(dt) for _ in range(3))
        w1, w2 = (rng.random((5000, 1)).astype(dt) for _ in range(2))
        idx = rng.integers(0, 300, 5000)
        a = meshlib._interp(base, d1, d2, w1, w2, idx)
        assert a.dtype == dt
        np.testing.assert_array_equal(a, meshlib._interp(base, d1, d2, w1, w2, idx, backend="numpy"))


def test_sample_texture_convention_and_reference():
    img = mf.quadrant_texture(4)
    np.testing.assert_allclose(sample_texture(img, [[0.25, 0.75]])[0], _rgb((255, 0, 0)))
    np.testing.assert_allclose(sample_texture(img, [[0.75, 0.25]])[0], _rgb((255, 255, 0)))
    np.testing.assert_allclose(sample_texture(img, [[1.25, -0.25]])[0], _rgb((255, 0, 0)))  # wrapped
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    h, w = 5, 7
    # Texel centres return the texel exactly.
    jj, ii = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    uv = np.stack([(ii.ravel() + 0.5) / w, 1 - (jj.ravel() + 0.5) / h], 1)
    np.testing.assert_allclose(sample_texture(img, uv), img.reshape(-1, 3) / 255.0, atol=1e-6)
    # Arbitrary uv (with wrapping) against a per-point loop.
    uv = rng.uniform(-3, 3, (300, 2))
    ref = []
    for u, v in uv:
        x, y = u * w - 0.5, (1 - v) * h - 0.5
        i, j = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - i, y - j
        c = lambda a, b: img[b % h, a % w].astype(float)
        ref.append((1 - fx) * (1 - fy) * c(i, j) + fx * (1 - fy) * c(i + 1, j) + (1 - fx) * fy * c(i, j + 1) + fx * fy * c(i + 1, j + 1))
    np.testing.assert_allclose(sample_texture(img, uv), np.array(ref) / 255.0, atol=1e-5)
    out = sample_texture(img, uv)
    assert out.dtype == np.float32 and out.shape == (300, 3)


def _two_quads():
    """Quad A (area 1, red), quad B (area 2, green), quad C (area 0.01, blue)."""
    def quad(x0, wdt, hgt, color, name):
        v = np.array([[x0, 0, 0], [x0 + wdt, 0, 0], [x0 + wdt, hgt, 0], [x0, hgt, 0]], dtype=np.float64)
        return MeshPart(v, np.array([[0, 1, 2], [0, 2, 3]]), color=np.array(color, np.float32), name=name)
    return Mesh([quad(0, 1, 1, (1, 0, 0), "A"), quad(1, 2, 1, (0, 1, 0), "B"), quad(3, 0.1, 0.1, (0, 0, 1), "C")])


def test_area_weighting_and_uniformity():
    mesh = _two_quads()
    n = 60000
    pos, col, nrm = sample_surface(mesh, n, 7)
    total = 3.01
    for ch, area in ((0, 1.0), (1, 2.0), (2, 0.01)):
        p = area / total
        frac = (col[:, ch] == 1).mean()
        assert abs(frac - p) < 5 * np.sqrt(p * (1 - p) / n), (ch, frac, p)
    np.testing.assert_allclose(nrm, np.broadcast_to([0, 0, 1.0], nrm.shape))
    # Uniform inside quad B: both triangles equally, x and y uniform.
    b = col[:, 1] == 1
    x = (pos[b, 0] - 1.0) / 2.0
    y = pos[b, 1]
    for t in (x, y):
        hist = np.histogram(t, bins=10, range=(0, 1))[0]
        expect = b.sum() / 10
        chi2 = ((hist - expect) ** 2 / expect).sum()
        assert chi2 < 35, chi2  # 9 dof; p ~ 1e-4
    upper = y > x  # triangle (0, 2, 3) of the unit-square coordinates
    assert abs(upper.mean() - 0.5) < 5 * np.sqrt(0.25 / b.sum())


def test_determinism_and_outputs():
    mesh = mf.make_grid_mesh(2000)
    a = sample_surface(mesh, 5000, 11)
    b = sample_surface(mesh, 5000, 11)
    c = sample_surface(mesh, 5000, 12)
    d = sample_surface(mesh, 5000, np.random.default_rng(11))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(a, d):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    pos, col, nrm = a
    assert pos.shape == (5000, 3) and pos.dtype == np.float64
    assert col.shape == (5000, 3) and col.dtype == np.float32 and col.min() >= 0 and col.max() <= 1
    assert nrm.shape == (5000, 3) and nrm.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0)
    # Points lie on their surface: the grid height field z = 0.05 sin(7x) cos(5y)
    # is matched up to the linear interpolation error of its triangles.
    assert np.abs(pos[:, 2] - 0.05 * np.sin(7 * pos[:, 0]) * np.cos(5 * pos[:, 1])).max() < 2e-3
    # Random order: the first half is not sorted by part.
    assert 0.2 < (pos[:2500, 0] < 0.5).mean() < 0.8
    pts = sample_points(mesh, 5000, 11)
    assert pts.shape == (5000, 6) and pts.dtype == np.float32
    np.testing.assert_array_equal(pts[:, :3], pos.astype(np.float32))
    np.testing.assert_array_equal(pts[:, 3:], col)
    assert sample_points(mesh).shape == (100_000, 6)
    assert sample_surface(mesh, 0, 0)[0].shape == (0, 3)
    with pytest.raises(ValueError):
        sample_surface(mesh, -1, 0)


def test_sampling_speed_1m_points_100k_faces():
    mesh = mf.make_grid_mesh(100_000)
    assert 95_000 < mesh.n_faces < 105_000
    sample_surface(mesh, 1_000_000, 0)  # warm-up (first touch of the memory)
    best = np.inf
    for seed in range(2):
        t = time.process_time()
        sample_surface(mesh, 1_000_000, seed)
        best = min(best, time.process_time() - t)
    # Measured about 0.25 s of CPU on one core here; the bound leaves room for a loaded machine.
    assert best < 0.8, best


# ---------------------------------------------------------------------------
# bad inputs


@pytest.fixture(scope="module")
def bad_corpus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad")
    return folder, mf.write_bad_corpus(folder)


def test_bad_corpus_raises_mesh_error(bad_corpus):
    folder, corpus = bad_corpus
    names = {Path(p).name for p in corpus}
    assert {"empty.obj", "truncated.obj", "garbage.obj", "nan.obj", "inf.obj", "zero_area.obj",
            "degenerate_single.obj"} <= names
    assert len(corpus) >= 20
    failures = []
    for path, keyword in corpus.items():
        try:
            load_mesh(path)
        except MeshError as e:
            msg = str(e)
            if e.path != os.fsdecode(path) or not msg.startswith(display_path(path) + ": "):
                failures.append(f"{display_path(path)}: error does not name the file: {msg}")
            if keyword.lower() not in msg.lower():
                failures.append(f"{display_path(path)}: {keyword!r} not in {msg!r}")
            if "\n" in msg:
                failures.append(f"{display_path(path)}: message is not one line")
            msg.encode("utf-8")  # printable, even for the non-UTF-8 name
        except Exception as e:  # noqa: BLE001 - any other type is the failure
            failures.append(f"{display_path(path)}: raised {type(e).__name__}: {e}")
        else:
            failures.append(f"{display_path(path)}: loaded without error")
    assert not failures, "\n".join(failures)


def test_outside_texture_never_opened(bad_corpus, monkeypatch):
    folder, corpus = bad_corpus
    secret = (folder / "secret.png").resolve()
    assert secret.is_file()
    opened = []
    import builtins

    import PIL.Image

    real_open, real_pil_open, real_read = builtins.open, PIL.Image.open, Path.read_bytes

    def spy_open(file, *a, **k):
        if isinstance(file, (str, bytes, os.PathLike)):
            opened.append(Path(os.fsdecode(file)).resolve())
        return real_open(file, *a, **k)

    def spy_pil(fp, *a, **k):
        if isinstance(fp, (str, os.PathLike)):
            opened.append(Path(fp).resolve())
        return real_pil_open(fp, *a, **k)

    def spy_read(self):
        opened.append(self.resolve())
        return real_read(self)

    monkeypatch.setattr(builtins, "open", spy_open)
    monkeypatch.setattr(PIL.Image, "open", spy_pil)
    monkeypatch.setattr(Path, "read_bytes", spy_read)
    outside = [p for p, kw in corpus.items() if kw == "outside"]
    assert len(outside) >= 5
    for path in outside:
        with pytest.raises(MeshError, match="outside"):
            load_mesh(path)
    assert opened, "the spies saw nothing"
    assert secret not in opened and (folder / "secret.mtl").resolve() not in opened
    # Widening root lets the same model read the file (so the refusal was the confinement).
    model = folder / "outside" / "model" / "model.obj"
    mesh = load_mesh(model, root=folder)
    assert secret in opened
    np.testing.assert_array_equal(mesh.parts[0].texture, mf.quadrant_texture(8))


# ---------------------------------------------------------------------------
# every valid file trimesh reads loads (issue 13)


def test_valid_objs_load_like_trimesh(tmp_path):
    import trimesh

    compared = 0
    for path, n_tri in mf.write_valid_objs(tmp_path).items():
        mesh = load_mesh(path)
        assert mesh.n_faces == n_tri, (path, mesh.n_faces)
        assert mesh.degraded == ()
        try:
            ref = trimesh.load(path, force="mesh", process=False)
        except Exception:  # noqa: BLE001 - trimesh's reader refuses tabs; ours must not
            assert Path(path).name == "comments_blank_crlf_tabs.obj"
            continue
        assert len(ref.faces) == n_tri
        assert _area(mesh) == pytest.approx(ref.area, rel=1e-9), path
        compared += 1
    assert compared >= 8


def test_obj_meshlab_and_vertex_colours_without_final_newline(tmp_path):
    # the two files of issue 13: vn between v, v x y z r g b, no newline at the end
    paths = mf.write_valid_objs(tmp_path)
    mesh = load_mesh(tmp_path / "meshlab.obj")
    np.testing.assert_allclose(mesh.parts[0].vertex_colors, np.tile([0.752941, 0.2, 0.1], (4, 1)), rtol=1e-6)
    mesh = load_mesh(tmp_path / "vertex_colours.obj")
    _check_tetra_colours(mesh)
    mesh = load_mesh(tmp_path / "vertex_colours_0_255.obj")
    np.testing.assert_allclose(np.sort(mesh.parts[0].vertex_colors.sum(1)), [1, 1, 1])
    assert len(paths) == len(mf.VALID_OBJS) + 1


def test_obj_several_materials_and_textures(tmp_path):
    mf.write_valid_objs(tmp_path)
    mesh = load_mesh(tmp_path / "multi.obj")
    a, b, c = (_part(mesh, n) for n in "abc")
    assert len(a.faces) == 2 and len(b.faces) == 1 and len(c.faces) == 1
    assert tuple(a.texture[0, 0]) == (255, 0, 0) and tuple(b.texture[0, 0]) == (0, 0, 255)
    assert c.texture is None and tuple(c.color) == (0, 1, 0)


def test_off_fused_header(tmp_path):
    # ModelNet writes "OFF<vertices> <faces> <edges>" on one line
    text = mf.write_off(tmp_path).read_text().replace("OFF\n", "OFF", 1)
    assert text.startswith("OFF4 4 0\n")
    (tmp_path / "fused.off").write_text(text)
    mesh = load_mesh(tmp_path / "fused.off")
    assert mesh.n_faces == 4 and _area(mesh) == pytest.approx(_area(load_mesh(tmp_path / "tetra.off")))


# ---------------------------------------------------------------------------
# missing materials: degraded, or refused with strict_materials


def test_missing_materials_degrade(tmp_path):
    corpus = mf.write_missing_material_corpus(tmp_path)
    assert len(corpus) == 3
    for path, want in corpus.items():
        mesh = load_mesh(path)
        assert len(mesh.degraded) == 1 and want["missing"] in mesh.degraded[0], mesh.degraded
        assert "missing" in mesh.degraded[0]
        (part,) = mesh.parts
        assert part.texture is None
        np.testing.assert_allclose(part.color, want["color"], rtol=1e-6)
        # the reasons survive validation and normalisation
        assert prepare_mesh(path).degraded == mesh.degraded
        with pytest.raises(MeshError, match=want["missing"]) as e:
            load_mesh(path, strict_materials=True)
        assert str(e.value).startswith(display_path(path) + ": ") and "\n" not in str(e.value)
    assert load_mesh(mf.write_textured_obj(tmp_path / "ok"), strict_materials=True).degraded == ()


def test_ply_and_gltf_missing_texture_degrade(tmp_path):
    ply = tmp_path / "ply" / "m.ply"
    ply.parent.mkdir()
    ply.write_text("ply\nformat ascii 1.0\ncomment TextureFile tex.png\nelement vertex 3\nproperty float x\n"
                   "property float y\nproperty float z\nproperty float s\nproperty float t\nelement face 1\n"
                   "property list uchar int vertex_indices\nend_header\n0 0 0 0 0\n1 0 0 1 0\n0 1 0 0 1\n3 0 1 2\n")
    mesh = load_mesh(ply)
    assert "tex.png" in mesh.degraded[0] and mesh.parts[0].texture is None
    np.testing.assert_allclose(mesh.parts[0].color, M.DEFAULT_COLOR)
    mf.write_png(ply.parent / "tex.png", mf.quadrant_texture(8))
    mesh = load_mesh(ply)
    assert mesh.degraded == () and mesh.parts[0].texture.shape == (8, 8, 3)

    import json

    g = mf.write_textured_gltf(tmp_path / "gltf")
    doc = json.loads(g.read_text())
    doc["images"][0] = {"uri": "gone.png"}
    g.write_text(json.dumps(doc))
    mesh = load_mesh(g)
    assert "gone.png" in mesh.degraded[0]
    assert all(p.texture is None for p in mesh.parts)
    with pytest.raises(MeshError, match="gone.png"):
        load_mesh(g, strict_materials=True)


def test_other_errors(tmp_path):
    with pytest.raises(MeshError, match="no such file"):
        load_mesh(tmp_path / "absent.obj")
    with pytest.raises(MeshError, match="not a regular file"):
        (tmp_path / "dir.obj").mkdir()
        load_mesh(tmp_path / "dir.obj")
    stl = mf.write_stl(tmp_path)
    with pytest.raises(MeshError, match="max_faces"):
        load_mesh(stl, max_faces=3)
    ply = mf.write_colored_ply(tmp_path)
    with pytest.raises(MeshError, match="max_faces"):
        load_mesh(ply, max_faces=3)
    small = mf.write_huge_obj(tmp_path, n_faces=2001, name="small")
    with pytest.raises(MeshError, match="2001 triangles.*max_faces=2000"):
        load_mesh(small, max_faces=2000)
    e = MeshError(b"/x/caf\xe9.obj", "bad\nthing")
    assert str(e) == "/x/caf\\xe9.obj: bad thing" and e.problem == "bad thing"
    e2 = pickle.loads(pickle.dumps(e))
    assert str(e2) == str(e) and e2.path == e.path
    assert isinstance(e, ValueError)
    with pytest.raises(MeshError, match="zero total surface area"):
        sample_surface(Mesh([MeshPart(np.zeros((3, 3)), np.array([[0, 1, 2]]))], source="mem"), 10, 0)
    with pytest.raises(MeshError, match="out of range"):
        M.validate_mesh(Mesh([MeshPart(np.zeros((3, 3)), np.array([[0, 1, 3]]))], source="mem"))


def test_huge_obj_refused_quickly(tmp_path):
    t = time.perf_counter()
    path = mf.write_huge_obj(tmp_path)
    t_write = time.perf_counter() - t
    size = path.stat().st_size
    assert 35e6 < size < 45e6  # ~8 bytes per face
    assert t_write < 5.0, t_write
    tracemalloc.start()
    t = time.perf_counter()
    try:
        with pytest.raises(MeshError, match="max_faces=3000000"):
            load_mesh(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    elapsed = time.perf_counter() - t
    assert elapsed < 5.0, elapsed
    assert peak < size / 2, (peak, size)  # streamed, not read whole
