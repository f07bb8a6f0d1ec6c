"""Ground-truth map helpers: compiled fast paths against numpy references, and what each fix does."""

import numpy as np
import pytest

from common import camera
from common import projection
from datagen import groundtruth as gt


def _sphere(n, r=0.4, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    nrm = p / np.linalg.norm(p, axis=1, keepdims=True)
    return r * nrm, nrm


@pytest.fixture(scope="module")
def sparse_maps():
    p, n = _sphere(60_000)
    K = camera.intrinsics(128)
    E = np.concatenate([camera.fixed_views(), camera.random_views(2, seed=1)])
    d, i = projection.project_points(p, K, E, 128, 128, 50)
    return p, n, K, E, d, i


def test_filter_compiled_equals_numpy(sparse_maps):
    pytest.importorskip("numba")
    *_, d, i = sparse_maps
    a = gt.see_through_filter(d, i)
    b = gt.see_through_filter(d, i, backend="numpy")
    assert a[2] == b[2] > 0
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_filter_replaces_specks_and_fills_holes():
    d = np.full((1, 5, 5), 2.0, np.float32)
    idx = np.arange(25, dtype=np.int64).reshape(1, 5, 5)
    d[0, 2, 2] = 2.5  # a speck of back surface
    d[0, 1, 3] = 0.0  # a hole
    idx[0, 1, 3] = -1
    d[0, :, 0] = 2.3  # a real edge: a column of a farther surface stays
    out, oi, n = gt.see_through_filter(d, idx, tolerance=0.01, votes=7, iterations=1)
    assert out[0, 2, 2] == 2.0 and oi[0, 2, 2] != 12
    assert out[0, 1, 3] == 2.0 and oi[0, 1, 3] >= 0
    np.testing.assert_array_equal(out[0, :, 0], np.float32(2.3))
    assert n == 2
    # the replaced pixel carries a neighbour's point, so attributes stay gathered from one point
    assert oi[0, 2, 2] in idx[0, 1:4, 1:4]


def test_plane_depth_compiled_equals_numpy(sparse_maps):
    pytest.importorskip("numba")
    p, n, K, E, d, i = sparse_maps
    a = gt.plane_depth(d, i, p, n, K, E)
    b = gt.plane_depth(d, i, p, n, K, E, backend="numpy")
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)


def test_plane_depth_is_exact_on_a_plane():
    """Points of a plane seen obliquely: the plane depth equals the exact depth at pixel centres."""
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-0.4, 0.4, (40_000, 2)), np.zeros(40_000)]  # the z = 0 plane
    pts = pts[:, [0, 2, 1]]  # now y = 0
    nrm = np.tile([0.0, 1.0, 0.0], (len(pts), 1))
    K = camera.intrinsics(64)
    E = camera.look_at([0.0, 1.0, 1.7])[None]
    d, i = projection.project_points(pts, K, E, 64, 64, 50)
    c = gt.plane_depth(d, i, pts, nrm, K, E, max_correction=0.05)
    # exact: intersect the pixel-centre rays with y = 0
    v, y, x = np.nonzero(i >= 0)
    uv = np.c_[x + 0.5, y + 0.5]
    R, t = E[0, :3, :3], E[0, :3, 3]
    dirs = np.c_[(uv - K[:2, 2]) / K[0, 0], np.ones(len(uv))] @ R  # world direction for camera z = 1
    centre = -R.T @ t
    z_exact = -centre[1] / dirs[:, 1]
    inner = (y > 2) & (y < 61) & (x > 2) & (x < 61)
    err_plain = np.abs(d[v, y, x] - z_exact)[inner]
    err_plane = np.abs(c[v, y, x] - z_exact)[inner]
    assert err_plane.max() < 1e-5
    assert err_plain.mean() > 10 * err_plane.mean()


def test_agreement_counts_off_and_empty_pixels():
    ref = np.zeros((1, 4, 4), np.float32)
    ref[0, 1:3, 1:3] = 2.0
    hit = ref > 0
    d = ref.copy()
    d[0, 1, 1] = 2.5  # off
    d[0, 2, 2] = 0.0  # empty
    d[0, 0, 0] = 2.0  # extra (the ray misses)
    a = gt.agreement(d, ref, hit)
    assert a["off_fraction"] == pytest.approx(0.5)
    assert a["extra_fraction"] == pytest.approx(0.25)
    assert a["object_pixels"] == 4


# --------------------------------------------------------------------------- edge pixels


def _two_layer_depth():
    """A near square (depth 1.8) in front of a far square (depth 2.3) on an empty background."""
    d = np.zeros((2, 24, 24), np.float32)
    d[:, 4:20, 4:20] = 2.3
    d[:, 8:14, 8:14] = 1.8
    return d


def test_edge_pixels_mark_silhouette_and_depth_steps_only():
    d = _two_layer_depth()
    e = gt.edge_pixels(d, 0.02)
    assert e[0, 3, 10] and e[0, 4, 10]  # both sides of the silhouette
    assert e[0, 7, 10] and e[0, 8, 10]  # both sides of the depth step
    assert not e[0, 2, 10] and not e[0, 10, 10] and not e[0, 16, 16]  # background, near interior, far interior
    # a gentle slope is not a step
    slope = d.copy()
    slope[:, 4:20, 4:20] += np.linspace(0, 0.15, 16, dtype=np.float32)[None, None]
    assert not gt.edge_pixels(slope, 0.02)[0, 16, 16]
    # where the alpha hint disagrees with the projection, only in the hinted views
    hint = d > 0
    hint[:, 16, 16] = False
    e = gt.edge_pixels(d, 0.02, hint, np.array([True, False]))
    assert e[0, 16, 16] and not e[1, 16, 16]


def test_edge_pixels_compiled_equals_numpy(sparse_maps):
    pytest.importorskip("numba")
    *_, d, _ = sparse_maps
    rng = np.random.default_rng(0)
    hint = rng.random(d.shape) < 0.5
    views = np.arange(len(d)) % 2 == 0
    a = gt.edge_pixels(d, 0.02, hint, views)
    b = gt.edge_pixels(d, 0.02, hint, views, backend="numpy")
    assert 0 < a.mean() < 1
    np.testing.assert_array_equal(a, b)


def test_resolve_edges_follows_the_centre_ray():
    """Misses are cleared; a pixel whose winner is the near surface while its centre ray
    meets the far one takes a far neighbour's point and the ray's depth."""
    d = _two_layer_depth()[:1]
    K = camera.intrinsics(24)
    E = camera.fixed_views()[:1]
    # one point per pixel, at the pixel's depth on its centre ray
    ys, xs = np.nonzero(d[0] > 0)
    pix = np.stack([xs + 0.5, ys + 0.5], 1)
    pts = camera.unproject(pix, d[0, ys, xs], K, E[0])
    index = np.full(d.shape, -1, np.int64)
    index[0, ys, xs] = np.arange(len(ys))
    ray_z = d.copy()
    ray_z[0, 4, :] = 0  # the true silhouette: row 4 is background
    ray_z[0, 8, 8:14] = 2.3  # and row 8 sees the far square
    edge = gt.edge_pixels(d, 0.02)

    def cast(v, y, x):
        z = ray_z[v, y, x]
        return z, z > 0

    for backend in ("auto", "numpy"):
        nd, ni, st = gt.resolve_edges(d, index, edge, cast, pts, None, K, E, 0.02, backend=backend)
        assert (nd[0, 4] == 0).all() and (ni[0, 4] == -1).all()
        assert st["cleared"] == 16 and st["repointed"] == 6 and st["unmatched"] == 0
        np.testing.assert_allclose(nd[0, 8, 8:14], 2.3)
        # the new winners are far-square points next to the pixel
        z_new = camera.to_camera(pts[ni[0, 8, 8:14]], E[0])[:, 2]
        np.testing.assert_allclose(z_new, 2.3, atol=1e-5)
        assert (ni[0, 10, 10] == index[0, 10, 10]) and nd[0, 10, 10] == d[0, 10, 10]  # interior untouched


def test_resolve_edges_compiled_equals_numpy(sparse_maps):
    pytest.importorskip("numba")
    p, n, K, E, d, i = sparse_maps
    edge = gt.edge_pixels(d, 0.02)
    rng = np.random.default_rng(1)
    z = d + rng.normal(0, 0.02, d.shape).astype(np.float32)
    hit = rng.random(d.shape) < 0.9

    def cast(v, y, x):
        return z[v, y, x], hit[v, y, x]

    for normals in (None, n):
        a = gt.resolve_edges(d, i, edge, cast, p, normals, K, E, 0.02)
        b = gt.resolve_edges(d, i, edge, cast, p, normals, K, E, 0.02, backend="numpy")
        assert a[2] == b[2] and a[2]["repointed"] > 0 and a[2]["cleared"] > 0
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
