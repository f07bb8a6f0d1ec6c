"""The point projection against a materialised (U H) x (U W) buffer reference."""

import numpy as np
import pytest

from common import camera
from common import projection


def reference_projection(points, K, E, H, W, U):
    """Obviously-correct reference: materialise the sub-pixel buffer, z-test per sub-pixel, min-pool."""
    V = len(E)
    depth = np.zeros((V, H, W), np.float32)
    index = np.full((V, H, W), -1, np.int64)
    for v in range(V):
        buf_z = np.full((U * H, U * W), np.inf, np.float32)
        buf_i = np.full((U * H, U * W), -1, np.int64)
        cam = points @ E[v, :3, :3].T + E[v, :3, 3]
        for i, (x, y, z) in enumerate(cam):
            if z <= projection.NEAR:
                continue
            u = K[0, 0] * x / z + K[0, 1] * (y / z) + K[0, 2]
            w = K[1, 1] * y / z + K[1, 2]
            su, sv = int(np.floor(U * u)), int(np.floor(U * w))
            if not (0 <= su < U * W and 0 <= sv < U * H):
                continue
            zf = np.float32(z)
            if zf < buf_z[sv, su] or (zf == buf_z[sv, su] and i < buf_i[sv, su]):
                buf_z[sv, su] = zf
                buf_i[sv, su] = i
        for py in range(H):
            for px in range(W):
                bz = buf_z[py * U:(py + 1) * U, px * U:(px + 1) * U]
                bi = buf_i[py * U:(py + 1) * U, px * U:(px + 1) * U]
                if np.isfinite(bz).any():
                    m = bz.min()
                    cand = bi[bz == m]
                    depth[v, py, px] = m
                    index[v, py, px] = cand.min()
    return depth, index


@pytest.mark.parametrize("U", [1, 2, 5, 7])
@pytest.mark.parametrize("seed", [0, 1])
def test_equals_materialised_buffer(U, seed):
    rng = np.random.default_rng(seed)
    H = W = 12
    K = camera.intrinsics(W)
    E = np.concatenate([camera.fixed_views()[:3], camera.random_views(1, seed=seed)])
    pts = rng.uniform(-0.5, 0.5, size=(400, 3))
    pts[:20] = pts[20:40]  # exact duplicates: ties go to the lowest index
    pts[50] = [0, 0, 2.5]  # behind some cameras, in front of others
    d, i = projection.project_points(pts, K, E, H, W, U)
    rd, ri = reference_projection(pts, K, E, H, W, U)
    np.testing.assert_array_equal(d, rd)
    np.testing.assert_array_equal(i, ri)
    # the index gathers the point that gave the depth
    cam = camera.to_camera(pts, E)[..., 2]
    vv, yy, xx = np.nonzero(i >= 0)
    np.testing.assert_array_equal(cam[vv, i[vv, yy, xx]].astype(np.float32), d[vv, yy, xx])


def test_gather_fills_empty():
    idx = np.array([[0, -1], [2, 1]])
    vals = np.array([[1, 1, 1], [2, 2, 2], [3, 3, 3]], np.uint8)
    out = projection.gather(idx, vals)
    assert out.shape == (2, 2, 3)
    np.testing.assert_array_equal(out[0, 1], 0)
    np.testing.assert_array_equal(out[1, 0], 3)


def test_bad_inputs():
    K = camera.intrinsics(8)
    E = camera.fixed_views()
    with pytest.raises(ValueError, match=r"\(P, 3\)"):
        projection.project_points(np.zeros((5, 2)), K, E, 8, 8)
    with pytest.raises(ValueError, match="extrinsics"):
        projection.project_points(np.zeros((5, 3)), K, E[0], 8, 8)
    with pytest.raises(ValueError, match="U must"):
        projection.project_points(np.zeros((5, 3)), K, E, 8, 8, U=0)
    d, i = projection.project_points(np.zeros((0, 3)), K, E, 8, 8)
    assert d.shape == (8, 8, 8) and (i == -1).all() and (d == 0).all()


def _sphere_points(n, r, rng):
    p = rng.normal(size=(n, 3))
    return r * p / np.linalg.norm(p, axis=1, keepdims=True)


def _analytic_sphere_depth(r, K, E, H, W):
    """Exact z-depth of a sphere at the origin through pixel centres (0 where missed)."""
    uv = camera.pixel_centers(H, W).reshape(-1, 2)
    Kinv = np.linalg.inv(K)
    out = np.zeros((len(E), H * W))
    for v, Ev in enumerate(E):
        R, t = Ev[:3, :3], Ev[:3, 3]
        c = -R.T @ t
        d = (np.c_[uv, np.ones(len(uv))] @ Kinv.T) @ R  # world directions with camera z = 1
        a = (d * d).sum(1)
        b = 2 * d @ c
        cc = c @ c - r * r
        disc = b * b - 4 * a * cc
        hit = disc >= 0
        s = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0))) / (2 * a), 0)
        out[v] = np.where(hit, s, 0)  # s is the camera z because direction has z = 1
    return out.reshape(len(E), H, W)


def test_dense_sphere_depth_matches_analytic_and_see_through_is_bounded():
    """Point-projected depth of a sampled sphere against the exact ray-cast depth at pixel centres."""
    rng = np.random.default_rng(0)
    r = 0.4
    H = W = 256
    K = camera.intrinsics(W)
    E = camera.fixed_views()[:2]
    exact = _analytic_sphere_depth(r, K, E, H, W)
    obj = exact > 0
    pixel_area = (2.0 / K[0, 0]) ** 2  # a pixel's footprint at depth 2
    sphere_area = 4 * np.pi * r * r
    fractions = {}
    for per_pixel in (1.0, 16.0):
        pts = _sphere_points(int(per_pixel * sphere_area / pixel_area), r, rng)
        d, _ = projection.project_points(pts, K, E, H, W, U=50)
        bad = obj & ((np.abs(d - exact) > 0.02) | (d == 0))
        fractions[per_pixel] = bad.sum() / obj.sum()
        both = obj & (d > 0)
        assert np.median(np.abs(d - exact)[both]) < 0.005
    # about one point per pixel: the back shows through (DESIGN: 14% for 100K points on a smaller sphere)
    assert fractions[1.0] > 0.10
    # dense sampling: the front surface nearly everywhere
    assert fractions[16.0] < 0.02


@pytest.mark.parametrize("centred", [False, True], ids=["project_points", "project_points_centred"])
def test_numba_and_numpy_backends_agree(centred):
    pytest.importorskip("numba")
    rng = np.random.default_rng(1 if centred else 5)
    pts = rng.uniform(-0.4, 0.4, size=(30000, 3)) if centred else rng.uniform(-0.5, 0.5, size=(20000, 3))
    K = camera.intrinsics(64)
    E = np.concatenate([camera.fixed_views(), camera.random_views(3, seed=0 if centred else 2)])
    for U in (1, 5, 50):
        if centred:
            a = projection.project_points_centred(pts, K, E, 64, 64, U, 0.01)
            b = projection.project_points_centred(pts, K, E, 64, 64, U, 0.01, backend="numpy")
        else:
            a = projection.project_points(pts, K, E, 64, 64, U, backend="numba")
            b = projection.project_points(pts, K, E, 64, 64, U, backend="numpy")
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


def test_compiled_kernels_come_from_the_disk_cache_in_a_new_process():
    """A kernel that closes over another compiled function misses numba's disk cache in
    every new process (about 2 s of compilation per process, and one more cache entry
    each time); the module-level kernels are found again."""
    pytest.importorskip("numba")
    import subprocess
    import sys

    code = (
        "import numpy as np\n"
        "from common import camera, projection as P\n"
        "from datagen import groundtruth as G\n"
        "from datagen.groundtruth import filters, planes\n"
        "K, E = camera.intrinsics(16), camera.fixed_views()\n"
        "pts = np.random.default_rng(0).uniform(-0.4, 0.4, (500, 3))\n"
        "d, i = P.project_points_centred(pts, K, E, 16, 16, 5, 0.01)\n"
        "P.project_points(pts, K, E, 16, 16, 5)\n"
        "d, i, _ = G.see_through_filter(d, i)\n"
        "G.plane_depth(d, i, pts, pts / np.linalg.norm(pts, axis=1, keepdims=True), K, E)\n"
        "ks = [P._centred_nb, P._scatter_nb, filters._filter_nb, planes._plane_nb]\n"
        "print(sum(len(k.stats.cache_misses) for k in ks), sum(len(k.stats.cache_hits) for k in ks))\n"
    )
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
            for _ in range(2)]
    misses, hits = (int(x) for x in runs[1].stdout.split())
    assert (misses, hits) == (0, 4), runs[1].stdout
