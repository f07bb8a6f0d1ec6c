"""Joint fusion and its outlier filters, on analytic scenes with known answers."""

import logging

import numpy as np
import pytest

from common import camera
from common import projection
from recon.ops import fusion

R_SPHERE = 0.4
RES = 256


def sphere_points(n, seed, radius=R_SPHERE):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    return radius * p / np.linalg.norm(p, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def scene():
    """Ground-truth-like views of a sphere: 1M points projected with U = 50 into the 8 fixed views
    (about 17 points per pixel, so no pixel of the disc is left empty by chance)."""
    K = camera.intrinsics(RES)
    E = camera.fixed_views()
    depth, _ = projection.project_points(sphere_points(1_000_000, 0), K, E, RES, RES, U=50)
    return depth, K, E


def footprint(K):
    """Largest pixel footprint on the sphere (object units): farthest sphere depth / focal length."""
    return (camera.CAMERA_DISTANCE + R_SPHERE) / K[0, 0]


# ----------------------------------------------------------------------------
# known answers on the sphere


def test_fused_sphere_lies_on_sphere(scene):
    depth, K, E = scene
    pts, pix = fusion.fuse_depth(depth, K, E)
    assert pts.dtype == np.float32 and pix.dtype == np.int64
    assert pts.shape[0] == int((depth > 0).sum())
    # a pixel-centre back-projection is off the surface by at most the lateral
    # offset between the centre ray and the winning point: under one footprint
    tol = 1e-3 + footprint(K)
    err = np.abs(np.linalg.norm(pts, axis=1) - R_SPHERE)
    assert err.max() < tol
    filtered = fusion.fuse(depth, None, K, E)
    assert filtered.shape[1] == 3
    assert filtered.shape[0] >= 0.99 * pts.shape[0]
    assert np.abs(np.linalg.norm(filtered, axis=1) - R_SPHERE).max() < tol


def test_defaults_are_the_fixed_views(scene):
    depth, K, E = scene
    a, pa = fusion.fuse_depth(depth)
    b, pb = fusion.fuse_depth(depth, K, E)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(pa, pb)


def test_each_filter_keeps_the_surface(scene):
    depth, K, E = scene
    pts, pix = fusion.fuse_depth(depth, K, E)
    for keep in (
        fusion.vote_filter(pts, pix[:, 0], depth, K, E),
        fusion.vote_filter(pts, pix[:, 0], depth, K, E, depth_tolerance=0.02),
        fusion.radius_outlier_filter(pts),
        fusion.box_crop(pts),
    ):
        assert keep.dtype == bool and keep.shape == (pts.shape[0],)
        assert keep.mean() >= 0.99


# ----------------------------------------------------------------------------
# voting


def reference_votes(points, view, depth, K, E, start, tol):
    """Slow, obviously-correct vote count: one point and one view at a time."""
    V, H, W = depth.shape
    votes = np.full(len(points), start)
    for n, p in enumerate(points):
        for j in range(V):
            if j == view[n]:
                continue
            uv, z = camera.project(p[None], K, E[j])
            (u, v), z = uv[0], z[0]
            if z <= fusion.NEAR or not (0 <= u < W and 0 <= v < H):
                votes[n] += 1
                continue
            d = depth[j, int(np.floor(v)), int(np.floor(u))]
            if d > 0 and (tol is None or z >= d - tol):
                votes[n] += 1
    return votes


@pytest.mark.parametrize("tol", [None, 0.02])
def test_vote_filter_matches_reference(scene, tol):
    depth, K, E = scene
    rng = np.random.default_rng(3)
    pts, pix = fusion.fuse_depth(depth, K, E)
    sel = rng.choice(len(pts), 300, replace=False)
    extra = rng.uniform(-0.6, 0.6, size=(300, 3))  # free space, some outside images
    extra[:5] = [0.0, 0.0, 2.1]  # behind or near the cameras of some views
    points = np.concatenate([pts[sel], extra])
    view = np.concatenate([pix[sel, 0], rng.integers(0, 8, 300)])
    ref = reference_votes(points, view, depth, K, E, 1, tol)
    for threshold in (3, 5, 7):
        keep = fusion.vote_filter(points, view, depth, K, E, threshold=threshold, start=1, depth_tolerance=tol)
        np.testing.assert_array_equal(keep, ref >= threshold)


def cone_and_ray(points, E):
    """Per point and view: angular margin to the sphere's silhouette cone (rad, > 0 inside),
    and the depths along the view's z of the ray's entry into the sphere (nan if it misses)."""
    C = camera.camera_centers(E)  # (V, 3)
    out_margin = np.zeros((len(points), len(E)))
    out_zhit = np.full((len(points), len(E)), np.nan)
    for j, c in enumerate(C):
        ray = points - c
        s = np.linalg.norm(ray, axis=1)
        d = ray / s[:, None]
        axis = -c / np.linalg.norm(c)
        ang = np.arccos(np.clip(d @ axis, -1, 1))
        half = np.arcsin(R_SPHERE / np.linalg.norm(c))
        out_margin[:, j] = half - ang
        # ray c + t d hits |x| = R at t = -(c.d) - sqrt((c.d)^2 - |c|^2 + R^2)
        cd = d @ c
        disc = cd**2 - c @ c + R_SPHERE**2
        t1 = -cd - np.sqrt(np.where(disc > 0, disc, np.nan))
        out_zhit[:, j] = t1 * (d @ E[j, 2, :3])  # camera z of the entry point
    return out_margin, out_zhit


def shell_points(n, seed, lo, hi):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p * rng.uniform(lo, hi, size=(n, 1))


def test_silhouette_vote_removes_free_space_points(scene):
    """Points floating around the sphere: a view votes for one exactly when it lies in the
    view's silhouette cone (all project inside the images), so the answer is analytic."""
    depth, K, E = scene
    pts = shell_points(4000, 5, 0.43, 0.5)
    own = np.zeros(len(pts), dtype=np.int64)
    margin, _ = cone_and_ray(pts, E)
    px = 3.0 / K[0, 0]  # stay 3 pixels away from the silhouette edge
    clear = np.all(np.abs(margin[:, 1:]) > px, axis=1)
    expected_votes = 1 + (margin[:, 1:] > 0).sum(axis=1)
    keep = fusion.vote_filter(pts, own, depth, K, E, threshold=5, start=1)
    assert clear.sum() > 1000
    np.testing.assert_array_equal(keep[clear], expected_votes[clear] >= 5)
    removed = clear & (expected_votes < 5)
    assert removed.sum() > 500  # the planted outliers are there and all of them go


def test_depth_consistent_vote_removes_points_in_front_of_surface(scene):
    """Inside a silhouette, a point votes only when it is behind the visible surface."""
    depth, K, E = scene
    tol = 0.02
    pts = shell_points(4000, 6, 0.43, 0.5)
    own = np.zeros(len(pts), dtype=np.int64)
    margin, zhit = cone_and_ray(pts, E)
    z = camera.to_camera(pts, E)[..., 2].T  # (N, V)
    px = 3.0 / K[0, 0]
    # every tested point is clearly inside or outside each cone and clearly in front of or
    # behind the surface entry (beyond the tolerance plus a pixel footprint of depth slope)
    gap = np.where(margin > 0, np.abs(z - zhit), np.inf)
    clear = np.all((np.abs(margin[:, 1:]) > px) & (gap[:, 1:] > tol + 0.03), axis=1)
    inside = margin[:, 1:] > 0
    behind = np.nan_to_num(z[:, 1:] - zhit[:, 1:], nan=0.0) > 0
    expected_votes = 1 + (inside & behind).sum(axis=1)
    keep = fusion.vote_filter(pts, own, depth, K, E, threshold=5, start=1, depth_tolerance=tol)
    assert clear.sum() > 500
    np.testing.assert_array_equal(keep[clear], expected_votes[clear] >= 5)
    sil = fusion.vote_filter(pts, own, depth, K, E, threshold=5, start=1)
    # some points pass the silhouette test but not the depth test
    assert (sil & ~keep & clear).sum() > 50


# ----------------------------------------------------------------------------
# radius filter and box


def test_radius_filter_matches_brute_force():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 0.08, size=(1500, 3))
    pts[:10] = pts[10:20]  # duplicates count as neighbours
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    for radius, k in ((0.012, 6), (0.01, 3), (0.02, 30), (0.012, 0)):
        others = (d <= radius).sum(axis=1) - 1
        np.testing.assert_array_equal(fusion.radius_outlier_filter(pts, radius, k), others >= k)


def test_radius_filter_removes_isolated_points(scene):
    depth, K, E = scene
    surf, _ = fusion.fuse_depth(depth, K, E)
    rng = np.random.default_rng(1)
    iso = rng.uniform(-0.5, 0.5, size=(3000, 3))
    iso = iso[np.abs(np.linalg.norm(iso, axis=1) - R_SPHERE) > 0.05][:300]
    # keep them apart from each other too
    dd = np.linalg.norm(iso[:, None] - iso[None], axis=-1) + np.eye(len(iso))
    iso = iso[dd.min(axis=1) > 0.05]
    assert len(iso) > 100
    keep = fusion.radius_outlier_filter(np.concatenate([surf, iso]))
    assert not keep[len(surf):].any()
    assert keep[:len(surf)].mean() >= 0.99


def test_box_crop():
    pts = np.array([[0.52, -0.52, 0.0], [0.5201, 0, 0], [0, 0, -0.53], [0.1, 0.2, 0.3], [3, 3, 3]], np.float32)
    np.testing.assert_array_equal(fusion.box_crop(pts), [True, False, False, True, False])
    np.testing.assert_array_equal(fusion.box_crop(pts, half=0.6), [True, True, True, True, False])


def test_fuse_removes_planted_outliers(scene):
    """Far points (box), a floating patch off the silhouettes (vote) and isolated pixels (radius)."""
    depth, K, E = scene
    d = depth.copy()
    # a 6 x 6 patch of background pixels in view 0 at depth 2.0: a dense floater beside the sphere
    assert not (d[0, 10:16, 10:16] > 0).any()
    d[0, 10:16, 10:16] = 2.0
    # single background pixels with a depth far behind the object: outside the box
    d[1, 5, 5] = d[2, 250, 3] = 3.5
    # single foreground pixels pulled 0.08 towards the camera: isolated points in front
    fg = np.argwhere(d[3] > 0)[::997][:20]
    d[3, fg[:, 0], fg[:, 1]] -= 0.08
    clean = fusion.fuse(depth, None, K, E)
    out = fusion.fuse(d, None, K, E)
    err = np.abs(np.linalg.norm(out, axis=1) - R_SPHERE)
    assert err.max() < 1e-3 + footprint(K)
    assert out.shape[0] >= 0.99 * clean.shape[0]
    # each filter alone takes out its own kind
    off = dict(vote=False, box=False, radius=False)
    for name, kind_err in (("vote", 0.05), ("box", 1.0), ("radius", 0.05)):
        one = fusion.fuse(d, None, K, E, fusion.FusionConfig(**{**off, name: True}))
        none = fusion.fuse(d, None, K, E, fusion.FusionConfig(**off))
        e1 = np.abs(np.linalg.norm(one, axis=1) - R_SPHERE)
        e0 = np.abs(np.linalg.norm(none, axis=1) - R_SPHERE)
        assert (e1 > kind_err).sum() < (e0 > kind_err).sum(), name


def test_vote_fallback_and_radius_skip(caplog):
    """Fewer than 2048 survivors: the unfiltered cloud is kept (and logged); < 500 points: no radius filter."""
    K = camera.intrinsics(64)
    E = camera.fixed_views()
    depth = np.zeros((8, 64, 64), np.float32)
    depth[0, 30:33, 30:33] = 2.0  # 9 points seen by view 0 only: voting would drop them all
    with caplog.at_level(logging.INFO, logger="recon.ops.fusion"):
        out = fusion.fuse(depth, None, K, E)
    assert out.shape == (9, 3)
    assert "unfiltered" in caplog.text and "radius filter skipped" in caplog.text
    cfg = fusion.FusionConfig(vote_fallback_min_points=0, radius=False)
    assert fusion.fuse(depth, None, K, E, cfg).shape == (0, 3)


# ----------------------------------------------------------------------------
# colour


def test_fuse_textured_reads_each_pixel(scene):
    depth, K, E = scene
    rng = np.random.default_rng(2)
    tex = rng.integers(0, 256, size=depth.shape + (3,), dtype=np.uint8)
    cloud = fusion.fuse_textured(depth, tex, K, E)
    pts, pix = fusion.fuse_depth(depth, K, E)
    assert cloud.shape == (len(pts), 6) and cloud.dtype == np.float32
    np.testing.assert_array_equal(cloud[:, :3], pts)
    np.testing.assert_allclose(cloud[:, 3:], tex[pix[:, 0], pix[:, 1], pix[:, 2]] / 255.0, atol=1e-7)
    filt, fpix = fusion.fuse(depth, tex, K, E, return_pix=True)
    np.testing.assert_allclose(filt[:, 3:], tex[fpix[:, 0], fpix[:, 1], fpix[:, 2]] / 255.0, atol=1e-7)


def test_nearest_texture_fill_hand_placed():
    """One view: the depth pixel (5, 5) has invalid texture; the nearest valid one is (5, 8)."""
    E = camera.fixed_views()[:1]
    K = camera.intrinsics(16)
    depth = np.zeros((1, 16, 16), np.float32)
    depth[0, 5, 5] = 2.0
    depth[0, 12, 12] = 2.0
    tex = np.zeros((1, 16, 16, 3), np.uint8)
    valid = np.zeros((1, 16, 16), bool)
    valid[0, 5, 8] = True  # distance 3 from (5, 5)
    tex[0, 5, 8] = (200, 10, 30)
    valid[0, 9, 1] = True  # distance 5 from (5, 5), and farther from (12, 12) than the next
    tex[0, 9, 1] = (1, 2, 3)
    valid[0, 12, 12] = True  # the second depth pixel's own texture is valid
    tex[0, 12, 12] = (7, 8, 9)
    cloud = fusion.fuse_depth_with_texture(depth, tex, valid, K, E)
    np.testing.assert_allclose(cloud[:, 3:] * 255, [[200, 10, 30], [7, 8, 9]], atol=1e-4)
    # S_d+t has exactly the shape of S_d
    np.testing.assert_array_equal(cloud[:, :3], fusion.fuse_depth(depth, K, E)[0])


def test_nearest_texture_fill_matches_brute_force():
    rng = np.random.default_rng(4)
    V, H, W = 2, 24, 20
    depth = np.where(rng.random((V, H, W)) < 0.5, 2.0, 0.0).astype(np.float32)
    valid = rng.random((V, H, W)) < 0.1
    vv, yy, xx = np.mgrid[0:V, 0:H, 0:W]
    tex = np.stack([yy, xx, vv], axis=-1).astype(np.uint8)  # the colour names its pixel
    E = camera.fixed_views()[:V]
    cloud = fusion.fuse_depth_with_texture(depth, tex, valid, camera.intrinsics(W, H), E)
    _, pix = fusion.fuse_depth(depth, camera.intrinsics(W, H), E)
    got = np.rint(cloud[:, 3:] * 255).astype(int)  # (v, u, view) of the pixel the colour came from
    for (view, v, u), (gv, gu, gview) in zip(pix, got):
        assert gview == view and valid[view, gv, gu]
        cand = np.argwhere(valid[view])
        best = np.min((cand[:, 0] - v) ** 2 + (cand[:, 1] - u) ** 2)
        assert (gv - v) ** 2 + (gu - u) ** 2 == best
        if valid[view, v, u]:
            assert (gv, gu) == (v, u)


def test_partial_from_coords_round_trip(scene):
    depth, K, E = scene
    coord = camera.coord_image(depth[2], K, E[2])
    mask = depth[2] > 0
    pts = fusion.partial_from_coords(coord, mask)
    ref, _ = camera.depth_to_points(depth[2], K, E[2])
    np.testing.assert_allclose(pts, ref, atol=1e-6)
    rgb = np.full(coord.shape, 51, np.uint8)
    pdt = fusion.partial_from_coords(coord, mask, rgb)
    assert pdt.shape == (mask.sum(), 6)
    np.testing.assert_allclose(pdt[:, 3:], 0.2, atol=1e-7)


# ----------------------------------------------------------------------------
# input checks


def test_bad_inputs_raise():
    depth = np.zeros((8, 16, 16), np.float32)
    with pytest.raises(ValueError, match="depth must be"):
        fusion.fuse_depth(np.zeros((16, 16), np.float32))
    with pytest.raises(ValueError, match="extrinsics must be"):
        fusion.fuse_depth(depth, camera.intrinsics(16), np.zeros((3, 4, 4)))
    with pytest.raises(ValueError, match="texture must be"):
        fusion.fuse_textured(depth, np.zeros((8, 16, 16, 3), np.float32))
    with pytest.raises(ValueError, match="pix_view must be"):
        fusion.vote_filter(np.zeros((4, 3)), np.zeros(3, int), depth)
    with pytest.raises(ValueError, match="points must be"):
        fusion.radius_outlier_filter(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="mask must be"):
        fusion.partial_from_coords(np.zeros((4, 4, 3)), np.zeros((4, 5), bool))
    with pytest.raises(ValueError, match="box_half"):
        fusion.FusionConfig(box_half=0)
