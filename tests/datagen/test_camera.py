import numpy as np
import pytest

from datagen import camera


def test_intrinsics_match_design():
    K = camera.intrinsics(256)
    np.testing.assert_array_equal(K, [[480, 0, 128], [0, 480, 128], [0, 0, 1]])
    K64 = camera.intrinsics(64)
    assert K64[0, 0] == pytest.approx(120.0) and K64[0, 2] == 32.0
    # FOV 29.86 degrees
    assert np.degrees(2 * np.arctan(128 / 480)) == pytest.approx(29.86, abs=0.01)


def test_fixed_views_exactly_where_design_says():
    pos = camera.fixed_view_positions()
    s = 2 / np.sqrt(3)
    expected = s * np.array(
        [(1, -1, -1), (1, -1, 1), (1, 1, 1), (1, 1, -1), (-1, 1, -1), (-1, 1, 1), (-1, -1, 1), (-1, -1, -1)]
    )
    np.testing.assert_allclose(pos, expected, atol=1e-15)
    E = camera.fixed_views()
    np.testing.assert_allclose(camera.camera_centers(E), expected, atol=1e-12)
    for Ei, p in zip(E, expected):
        R = Ei[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # the origin is straight ahead at distance 2
        np.testing.assert_allclose(Ei[:3, 3], [0, 0, 2], atol=1e-12)
        # the image's down axis points against world up
        assert R[1] @ np.array([0, 1, 0]) < 0


def test_look_at_opencv_axes():
    E = camera.look_at((0, 0, 2))  # camera on +z looking at the origin
    np.testing.assert_allclose(E[:3, :3], [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-12)
    # a point to the world's +y appears above the centre (smaller v)
    K = camera.intrinsics(256)
    uv, z = camera.project(np.array([[0.0, 0.1, 0.0]]), K, E)
    assert uv[0, 1] < 128 and z[0] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="parallel"):
        camera.look_at((0, 2, 0))


def test_project_unproject_round_trip():
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.5, 0.5, size=(1000, 3))
    K = camera.intrinsics(256)
    E = np.concatenate([camera.fixed_views(), camera.random_views(4, seed=1)])
    uv, z = camera.project(p, K, E)
    q = camera.unproject(uv, z, K, E)
    np.testing.assert_allclose(q, np.broadcast_to(p, q.shape), atol=1e-12)
    # single-view form
    uv1, z1 = camera.project(p, K, E[3])
    np.testing.assert_allclose(camera.unproject(uv1, z1, K, E[3]), p, atol=1e-12)


def test_depth_map_to_points_and_back():
    K = camera.intrinsics(32)
    E = camera.fixed_views()[:2]
    rng = np.random.default_rng(3)
    depth = np.where(rng.random((2, 32, 32)) < 0.3, rng.uniform(1.6, 2.4, (2, 32, 32)), 0).astype(np.float32)
    pts, pix = camera.depth_to_points(depth, K, E)
    assert len(pts) == np.count_nonzero(depth)
    # projecting each point into its own view lands in the centre of its pixel with its depth
    for v in range(2):
        sel = pix[:, 0] == v
        uv, z = camera.project(pts[sel], K, E[v])
        np.testing.assert_allclose(uv, pix[sel][:, [2, 1]] + 0.5, atol=1e-9)
        np.testing.assert_allclose(z, depth[v][pix[sel][:, 1], pix[sel][:, 2]], rtol=1e-6)


def test_random_views_seeded_and_in_band():
    a = camera.random_view_positions(500, seed=7, elevation_range=(-10, 40))
    b = camera.random_view_positions(500, seed=7, elevation_range=(-10, 40))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 2.0)
    elev = np.degrees(np.arcsin(a[:, 1] / 2.0))
    assert elev.min() >= -10 - 1e-9 and elev.max() <= 40 + 1e-9
    assert not np.array_equal(a, camera.random_view_positions(500, seed=8, elevation_range=(-10, 40)))
    with pytest.raises(ValueError):
        camera.random_view_positions(3, seed=0, elevation_range=(50, 10))
