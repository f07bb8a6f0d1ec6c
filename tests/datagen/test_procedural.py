"""Tests of the procedural shape library and its primitives."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from datagen.procedural import primitives as P
from datagen import procedural as pr
from datagen.mesh.meshdata import Mesh

N_INST = 6
#: Families built standing on the plane y = 0.
GROUNDED = {"bench", "cabinet", "car", "chair", "display", "lamp", "loudspeaker", "sofa", "table", "bed", "bookshelf", "laptop", "motorcycle", "train"}


@pytest.fixture(scope="module")
def shapes() -> dict[str, list[Mesh]]:
    return {c: [pr.make_shape(c, i) for i in range(N_INST)] for c in pr.CATEGORIES}


def _weld(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Faces re-indexed over unique positions."""
    _, inv = np.unique(np.round(v, 9), axis=0, return_inverse=True)
    return inv.ravel()[f]


def _edge_balance(v, f) -> bool:
    """Every welded directed edge (a, b) occurs as often as (b, a): a union of closed, consistently wound surfaces."""
    wf = _weld(v, f)
    e = np.concatenate([wf[:, [0, 1]], wf[:, [1, 2]], wf[:, [2, 0]]])
    c = Counter(map(tuple, e.tolist()))
    return all(c.get((b, a), 0) == n for (a, b), n in c.items())


def _euler(prim: P.Prim) -> int:
    wf = _weld(prim.vertices, prim.faces)
    e = np.sort(np.concatenate([wf[:, [0, 1]], wf[:, [1, 2]], wf[:, [2, 0]]]), axis=1)
    return len(np.unique(wf)) - len(np.unique(e, axis=0)) + len(wf)


# --------------------------------------------------------------------------- primitives


@pytest.mark.parametrize(
    "prim, volume, euler",
    [
        (P.box((1, 2, 3)), 6.0, 2),
        (P.box((0.2, 0.5, 0.1), (1, 2, 3), R=P.rot("y", 0.7) @ P.rot("x", 0.3), n=1), 0.01, 2),
        # a prism over a regular n-gon: (n/2) r^2 sin(2 pi / n) * h
        (P.tube((0, 0, 0), (0.3, 1, 0.2), 0.5, n=16), 8 * 0.25 * np.sin(2 * np.pi / 16) * np.linalg.norm([0.3, 1, 0.2]), 2),
        (P.ellipsoid((1, 0, 0), (1, 2, 3), n=96, m=64), 4 / 3 * np.pi * 6, 2),
        (P.torus((0, 1, 0), 1.0, 0.2, axis="x", n=96, m=48), 2 * np.pi**2 * 0.04, 0),
        (P.hollow_extrude(P.circle(64, 1.0), P.circle(64, 0.5), 0, 1, axis="x"), np.pi * 0.75, 0),
        (P.extrude(np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), 0, 2, axis="y"), 2.0, 2),
        (P.cone((0, 0, 0), (0, 0, 1), 1.0, n=64), None, 2),
    ],
)
def test_primitive_closed_outward(prim, volume, euler):
    assert prim.faces.dtype == np.int64 and prim.vertices.dtype == np.float64
    assert prim.uv.shape == (len(prim.vertices), 2)
    assert prim.uv.min() >= 0 and prim.uv.max() <= 1
    assert _edge_balance(prim.vertices, prim.faces)
    vol = P.signed_volume(prim.vertices, prim.faces)
    assert vol > 0
    if volume is not None:
        assert vol == pytest.approx(volume, rel=0.01)
    assert _euler(prim) == euler


def test_box_outward_normals_point_away_from_centre():
    b = P.box((1, 2, 3), (5, 5, 5))
    a, c, d = (b.vertices[b.faces[:, k]] for k in range(3))
    n = np.cross(c - a, d - a)
    assert np.all(np.einsum("ij,ij->i", n, (a + c + d) / 3 - (5, 5, 5)) > 0)


def test_primitive_bad_input():
    with pytest.raises(ValueError, match="size"):
        P.box((1, 0, 1))
    with pytest.raises(ValueError, match="tube"):
        P.tube((0, 0, 0), (0, 0, 0), 1.0)
    with pytest.raises(ValueError, match="minor"):
        P.torus((0, 0, 0), 0.1, 0.2)
    with pytest.raises(ValueError, match="sections"):
        P.loft(np.zeros((1, 5, 3)))


# --------------------------------------------------------------------------- categories and API


def test_category_lists():
    assert len(pr.SEEN_CATEGORIES) == 13 and len(pr.UNSEEN_CATEGORIES) == 6
    assert pr.CATEGORIES == pr.SEEN_CATEGORIES + pr.UNSEEN_CATEGORIES
    assert not set(pr.SEEN_CATEGORIES) & set(pr.UNSEEN_CATEGORIES)
    assert set(pr.UNSEEN_CATEGORIES) == {"bed", "bookshelf", "guitar", "laptop", "motorcycle", "train"}
    for c in pr.CATEGORIES:
        d = pr.describe(c)
        assert isinstance(d, str) and len(d) > 10 and "\n" not in d


def test_bad_arguments():
    with pytest.raises(ValueError, match="'spaceship'"):
        pr.make_shape("spaceship", 0)
    with pytest.raises(ValueError, match="index"):
        pr.make_shape("chair", -1)
    with pytest.raises(ValueError, match="'spaceship'"):
        pr.describe("spaceship")


@pytest.mark.parametrize("category", pr.CATEGORIES)
def test_shapes_valid(shapes, category):
    for i, m in enumerate(shapes[category]):
        assert m.source == f"procedural/{category}/{i}/0"
        assert 300 <= m.n_faces <= 20000, (category, i, m.n_faces)
        names = [p.name for p in m.parts]
        assert len(names) == len(set(names)) >= 2
        for p in m.parts:
            v, f = p.vertices, p.faces
            assert v.dtype == np.float64 and v.ndim == 2 and v.shape[1] == 3
            assert f.dtype == np.int64 and f.ndim == 2 and f.shape[1] == 3
            assert np.isfinite(v).all()
            assert f.min() >= 0 and f.max() < len(v)
            area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
            assert area.min() > 1e-10, (category, i, p.name)
            assert p.uv is not None and p.uv.shape == (len(v), 2)
            assert p.uv.min() >= 0 and p.uv.max() <= 1
            assert p.color.shape == (3,) and p.color.dtype == np.float32
            assert 0 <= p.color.min() and p.color.max() <= 1
            if p.vertex_colors is not None:
                assert p.vertex_colors.shape == (len(v), 3) and p.vertex_colors.dtype == np.float32
                assert 0 <= p.vertex_colors.min() and p.vertex_colors.max() <= 1
            if p.texture is not None:
                assert p.texture.dtype == np.uint8 and p.texture.ndim == 3 and p.texture.shape[2] == 3
                assert max(p.texture.shape[:2]) <= 256
                assert p.texture.std() > 0
            # closed, consistently wound, outward
            assert _edge_balance(v, f), (category, i, p.name)
            assert P.signed_volume(v, f) > 0, (category, i, p.name)
        lo, hi = m.bounds()
        assert 0.3 < np.linalg.norm(hi - lo) < 3.5, (category, i)
        if category in GROUNDED:
            assert lo[1] > -0.1 * (hi[1] - lo[1]), "objects stand on the ground plane y = 0"
        # every shape has at least one textured or vertex-coloured part
        assert any(p.texture is not None or p.vertex_colors is not None for p in m.parts)


# --------------------------------------------------------------------------- determinism and variety


@pytest.mark.parametrize("category", ["chair", "guitar", "train"])
def test_deterministic(category):
    a, b = pr.make_shape(category, 3, 7), pr.make_shape(category, 3, 7)
    assert len(a.parts) == len(b.parts)
    for p, q in zip(a.parts, b.parts):
        assert p.name == q.name
        np.testing.assert_array_equal(p.vertices, q.vertices)
        np.testing.assert_array_equal(p.faces, q.faces)
        np.testing.assert_array_equal(p.color, q.color)
        assert (p.texture is None) == (q.texture is None)
        if p.texture is not None:
            np.testing.assert_array_equal(p.texture, q.texture)
    for other in (pr.make_shape(category, 4, 7), pr.make_shape(category, 3, 8)):
        same = a.n_vertices == other.n_vertices and all(
            np.array_equal(p.vertices, q.vertices) for p, q in zip(a.parts, other.parts)
        )
        assert not same


def test_seed_is_stable():
    # crc32-based, so it cannot change between interpreter runs (unlike hash())
    assert pr.shape_seed("chair", 0, 0) == pr.shape_seed("chair", 0, 0)
    assert len({pr.shape_seed(c, 0, 0) for c in pr.CATEGORIES}) == len(pr.CATEGORIES)


def _extent_ratios(m: Mesh) -> np.ndarray:
    lo, hi = m.bounds()
    e = hi - lo
    return e / np.linalg.norm(e)


@pytest.mark.parametrize("category", pr.CATEGORIES)
def test_variety(category):
    ms = [pr.make_shape(category, i) for i in range(12)]
    ratios = np.stack([_extent_ratios(m) for m in ms])
    assert ratios.std(axis=0).max() > 0.01, category
    assert len({m.n_faces for m in ms}) >= 3, category
    assert len({tuple(sorted(p.name for p in m.parts)) for m in ms}) >= 2 or len({m.n_faces for m in ms}) >= 6
    styles = {("tex" if p.texture is not None else "vc" if p.vertex_colors is not None else "plain") for m in ms for p in m.parts}
    assert len(styles) >= 2, category


def test_chair_arms_and_bases():
    chairs = [pr.make_shape("chair", i) for i in range(40)]
    with_arms = [m for m in chairs if any(p.name == "arms" for p in m.parts)]
    without = [m for m in chairs if not any(p.name == "arms" for p in m.parts)]
    assert with_arms and without
    # arms sit at the sides of the seat, above it
    for m in with_arms:
        parts = {p.name: p for p in m.parts}
        arm, seat = parts["arms"].vertices, parts["seat"].vertices
        assert arm[:, 1].max() > seat[:, 1].max() + 0.1
        assert arm[:, 0].max() > 0.9 * seat[:, 0].max() and arm[:, 0].min() < 0.9 * seat[:, 0].min()
    # leg counts vary: count connected pieces of the legs part
    legs = {len(np.unique(_components(next(p for p in m.parts if p.name == "legs")))) for m in chairs}
    assert len(legs) >= 3


def _components(p) -> np.ndarray:
    """Connected-component label of each welded vertex of a part (union-find over edges)."""
    wf = _weld(p.vertices, p.faces)
    n = wf.max() + 1
    parent = np.arange(n)

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in np.concatenate([wf[:, [0, 1]], wf[:, [1, 2]]]).tolist():
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
    return np.array([find(x) for x in np.unique(wf)])


def test_holes_and_thin_parts():
    # acoustic guitars have a sound hole through the body (genus 1), electric ones do not
    eulers = set()
    for i in range(16):
        body = next(p for p in pr.make_shape("guitar", i).parts if p.name == "body")
        eulers.add(_euler(P.Prim(body.vertices, body.faces, body.uv)))
    assert eulers == {0, 2}
    # lamp shades are hollow shells (genus 1) and poles are thin
    lamp = {p.name: p for p in pr.make_shape("lamp", 0).parts}
    assert _euler(P.Prim(lamp["shade"].vertices, lamp["shade"].faces, lamp["shade"].uv)) == 0
    # rifles are long and thin; airplane wings are thin
    for i in range(5):
        e = np.sort(np.ptp(pr.make_shape("rifle", i).bounds(), axis=0))
        assert e[2] / e[0] > 5
        wings = next(p for p in pr.make_shape("airplane", i).parts if p.name == "wings")
        we = np.ptp(wings.vertices, axis=0)
        assert we[1] < 0.2 * we[0]


def _part_mean_colour(p) -> np.ndarray:
    if p.texture is not None:
        return p.texture.reshape(-1, 3).mean(0) / 255.0 * p.color
    if p.vertex_colors is not None:
        return p.vertex_colors.mean(0)
    return p.color


def test_appearance_tells_parts_apart():
    d = []
    for i in range(30):
        parts = {p.name: _part_mean_colour(p) for p in pr.make_shape("chair", i).parts}
        d.append(np.linalg.norm(parts["seat"] - parts["legs"]))
    assert np.mean(np.array(d) > 0.05) > 0.8
    # instances of one category get different palettes
    cols = np.stack([_part_mean_colour(pr.make_shape("car", i).parts[0]) for i in range(8)])
    assert cols.std(axis=0).max() > 0.1


def test_textures_follow_obj_convention():
    # the wood texture is non-trivial and parts with a texture have a white base colour
    found = 0
    for c in ("table", "bed", "sofa", "laptop"):
        for i in range(4):
            for p in pr.make_shape(c, i).parts:
                if p.texture is not None:
                    found += 1
                    np.testing.assert_array_equal(p.color, np.ones(3, np.float32))
    assert found > 5


def _descriptor(m: Mesh, n: int = 4000) -> np.ndarray:
    """Normalised sorted bbox extents + histograms of distance to the centre and of height."""
    xyz, _, _ = pr._sample_preview(m, n, seed=0)
    lo, hi = m.bounds()
    xyz = (xyz - (lo + hi) / 2) / np.linalg.norm(hi - lo)
    ext = np.sort(np.ptp(xyz, axis=0))
    r = np.linalg.norm(xyz, axis=1)
    hr = np.histogram(r, bins=8, range=(0, 0.5))[0] / n
    hy = np.histogram(xyz[:, 1], bins=8, range=(-0.5, 0.5))[0] / n
    return np.concatenate([ext, hr, hy])


def test_unseen_differ_from_seen():
    desc = {c: np.stack([_descriptor(pr.make_shape(c, i)) for i in range(12)]) for c in pr.CATEGORIES}
    for c in pr.UNSEEN_CATEGORIES:
        mine = desc[c].mean(0)
        # how far two disjoint halves of this category's own instances are apart
        self_gap = np.linalg.norm(desc[c][:6].mean(0) - desc[c][6:].mean(0))
        nearest = min(np.linalg.norm(mine - desc[s].mean(0)) for s in pr.SEEN_CATEGORIES)
        assert nearest > 0 and nearest > self_gap, (c, nearest, self_gap)


def test_contact_sheet(tmp_path):
    from PIL import Image

    out = tmp_path / "sheet.png"
    pr.contact_sheet(out, categories=["chair", "guitar"], per_category=2, size=48)
    img = np.asarray(Image.open(out))
    assert img.shape[0] == 2 * 48 and img.shape[2] == 3
    tiles = img[:, -96:]
    assert (tiles < 250).any(axis=2).mean() > 0.05  # something was drawn


def test_preview_shows_the_object():
    img = pr.preview(pr.make_shape("table", 0), size=64)
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    fg = (img < 250).any(axis=2)
    assert 0.05 < fg.mean() < 0.9
    assert not fg[0].any() and not fg[-1].any()  # fits in the view
