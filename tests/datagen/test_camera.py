import numpy as np
import pytest

from common import camera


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


def _skewed_K(res):
    """Intrinsics with skew, unequal focal lengths and an off-centre principal point."""
    K = camera.intrinsics(res)
    K[0, 1], K[0, 0], K[1, 2] = 2.5, K[0, 0] * 1.2, K[1, 2] + 3.0
    return K


def test_matrix_builders():
    np.testing.assert_array_equal(camera.pinhole_intrinsics(100.0, 64, 48),
                                  [[100, 0, 32], [0, 100, 24], [0, 0, 1]])
    E = camera.look_at((0.4, 1.1, 1.6), (0.1, 0.0, -0.2))
    np.testing.assert_array_equal(camera.extrinsic_matrix(E[:3, :3], E[:3, 3]), E)
    C = camera.camera_to_world(E)
    np.testing.assert_allclose(C @ E, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(C, np.linalg.inv(E), atol=1e-12)
    np.testing.assert_allclose(C[:3, 3], camera.camera_centers(E), atol=1e-12)


def test_image_to_plane_inverts_K():
    K = _skewed_K(40)
    rng = np.random.default_rng(4)
    u, v = rng.uniform(-5, 45, 200), rng.uniform(-5, 45, 200)
    x, y = camera.image_to_plane(K, u, v)
    np.testing.assert_allclose(np.c_[x, y, np.ones_like(x)] @ K.T, np.c_[u, v, np.ones_like(u)], atol=1e-12)


@pytest.mark.parametrize("skew", [False, True])
def test_pixel_rays_against_K_inverse(skew):
    """The rays through the pixel centres against an independent ``R^T K^-1 [u + 0.5, v + 0.5, 1]``."""
    res = 24
    K = _skewed_K(res) if skew else camera.intrinsics(res)
    E = np.stack([camera.look_at((0.7, 1.1, 1.5)), camera.look_at((-1.2, 0.4, -1.4), (0.1, 0.2, 0.0))])
    v, u = np.mgrid[0:res, 0:res]
    pix = np.stack([u.ravel() + 0.5, v.ravel() + 0.5, np.ones(res * res)], axis=1)
    for e in E:
        R, t = e[:3, :3], e[:3, 3]
        ref = np.linalg.solve(K, pix.T).T @ R
        ref /= np.linalg.norm(ref, axis=1, keepdims=True)
        origin, d = camera.pixel_rays(e, K, res, res)
        np.testing.assert_allclose(origin, -R.T @ t, atol=1e-12)
        np.testing.assert_allclose(d, ref, atol=1e-12)
        # every ray projects to its pixel's centre
        uv, z = camera.project(origin + 0.7 * d, K, e)
        np.testing.assert_allclose(uv, pix[:, :2], atol=1e-9)
        assert (z > 0).all()
        o2, d2 = camera.pixel_rays(e, K, res, res, stride=5)
        np.testing.assert_array_equal(d2, d.reshape(res, res, 3)[::5, ::5].reshape(-1, 3))
    # listed pixels: one view's matrix, per-pixel matrices and view indices give the same rays
    rng = np.random.default_rng(1)
    rows, cols, views = rng.integers(0, res, 50), rng.integers(0, res, 50), rng.integers(0, 2, 50)
    o_v, d_v = camera.pixel_rays_at(E, K, rows, cols, views)
    o_n, d_n = camera.pixel_rays_at(E[views], K, rows, cols)
    np.testing.assert_array_equal(o_v, o_n)
    np.testing.assert_array_equal(d_v, d_n)
    o_1, d_1 = camera.pixel_rays_at(E[1], K, rows, cols)
    np.testing.assert_array_equal(d_1[views == 1], d_v[views == 1])
    np.testing.assert_array_equal(np.broadcast_to(o_1, (int((views == 1).sum()), 3)), o_v[views == 1])
