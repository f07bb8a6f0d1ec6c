"""recon.ops.geometry: torch twins of the camera functions and the joint projection, against numpy."""

import numpy as np
import pytest
import torch

from common import camera
from common import projection
from recon.ops import geometry
from recon.data.datasets import ModelRows
from tests.shardfixtures import make_fake_build


def _random_setup(seed, n=2000, views=None):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-0.7, 0.7, size=(n, 3))
    k = min(50, n // 4)
    P[n // 2 : n // 2 + k] = P[:k]  # exact duplicates: ties go to the lower index
    P[-k:] = rng.uniform(-3, 3, size=(k, 3))  # some behind cameras / outside the image
    E = camera.fixed_views() if views is None else camera.random_views(views, rng)
    return P, E


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 2e-3)])
def test_project_unproject_match_numpy(dtype, tol):
    P, E = _random_setup(0, 500, views=5)
    K = camera.intrinsics(64)
    uv_np, z_np = camera.project(P, K, E)
    uv, z = geometry.project(torch.tensor(P, dtype=dtype), K, torch.tensor(E))
    assert uv.shape == (5, 500, 2) and z.shape == (5, 500) and uv.dtype == dtype
    front = z_np > 0.1
    np.testing.assert_allclose(uv.double().numpy()[front], uv_np[front], rtol=0, atol=tol * 100)
    np.testing.assert_allclose(z.double().numpy(), z_np, rtol=0, atol=tol)
    back_np = camera.unproject(uv_np, z_np, K, E)
    back = geometry.unproject(torch.tensor(uv_np, dtype=dtype), torch.tensor(z_np, dtype=dtype), K, torch.tensor(E))
    np.testing.assert_allclose(back.double().numpy()[front], back_np[front], rtol=0, atol=tol * 10)
    # one extrinsic, and a batch of point sets
    uv1, z1 = geometry.project(torch.tensor(P), K, torch.tensor(E[2]))
    np.testing.assert_allclose(uv1.numpy()[front[2]], uv_np[2][front[2]], atol=1e-9)
    uvb, zb = geometry.project(torch.tensor(np.stack([P, P[::-1].copy()])), K, torch.tensor(E))
    assert uvb.shape == (2, 5, 500, 2)
    np.testing.assert_allclose(zb[1].numpy(), z_np[:, ::-1], atol=1e-12)


def test_unproject_project_round_trip():
    P, E = _random_setup(1, 300, views=3)
    P = P[:-50]
    K = torch.tensor(camera.intrinsics(256))
    uv, z = geometry.project(torch.tensor(P), K, torch.tensor(E))
    back = geometry.unproject(uv, z, K, torch.tensor(E))
    np.testing.assert_allclose(back.numpy(), np.broadcast_to(P, back.shape), atol=1e-12)


@pytest.mark.parametrize("n", [1, 7, 1000, 40000])
def test_camera_coords_bit_equal_to_numpy(n):
    rng = np.random.default_rng(n)
    P = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32).astype(np.float64)
    for E in (camera.fixed_views(), camera.random_views(5, rng)):
        ref = camera.to_camera(P, E)
        got = geometry.camera_coords_f64(torch.tensor(P), torch.tensor(E)).numpy()
        assert np.array_equal(got, ref)


def test_joint_projection_points_on_pixel_boundaries():
    """Points whose sub-pixel coordinate is (nearly) an integer: the floors must agree."""
    K = camera.intrinsics(24)
    E = camera.fixed_views()
    rng = np.random.default_rng(5)
    # back-project sub-pixel corners of every view at random depths: U u lands on integers
    pts = []
    for v in range(8):
        uv = rng.integers(0, 24 * 5, size=(400, 2)) / 5.0
        z = rng.uniform(1.6, 2.4, size=400)
        pts.append(camera.unproject(uv, z, K, E[v]))
    P = np.concatenate(pts).astype(np.float32)
    for U in (1, 5):
        d_np, i_np = projection.project_points(P, K, E, 24, 24, U)
        d, _, i = geometry.joint_projection(torch.tensor(P), None, K, torch.tensor(E), 24, 24, U)
        assert np.array_equal(d[0].numpy(), d_np) and np.array_equal(i[0].numpy(), i_np)


@pytest.mark.parametrize("U", [1, 5, 50])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joint_projection_equals_numpy_exactly(U, seed):
    P, E = _random_setup(seed)
    H, W = 24, 40
    K = camera.intrinsics(W, H)
    rng = np.random.default_rng(seed + 10)
    colors = rng.integers(0, 256, size=(len(P), 3), dtype=np.uint8)
    d_np, i_np = projection.project_points(P, K, E, H, W, U)
    d, t, i = geometry.joint_projection(torch.tensor(P), torch.tensor(colors), K, torch.tensor(E), H, W, U)
    assert d.shape == (1, 8, H, W) and d.dtype == torch.float32
    assert t.shape == (1, 8, H, W, 3) and t.dtype == torch.uint8 and i.dtype == torch.int64
    assert np.array_equal(d[0].numpy(), d_np)
    assert np.array_equal(i[0].numpy(), i_np)
    assert np.array_equal(t[0].numpy(), projection.gather(i_np, colors))
    assert (i_np >= 0).sum() > 100  # the test exercises real content


def test_joint_projection_float32_points_equal_numpy():
    P, E = _random_setup(3)
    P = P.astype(np.float32)
    K = camera.intrinsics(32)
    d_np, i_np = projection.project_points(P, K, E, 32, 32, 5)
    d, _, i = geometry.joint_projection(torch.tensor(P), None, K, torch.tensor(E), 32, 32, 5)
    assert np.array_equal(d[0].numpy(), d_np) and np.array_equal(i[0].numpy(), i_np)


def test_joint_projection_batched_valid_mask_and_lists():
    K = camera.intrinsics(32)
    E = camera.fixed_views()
    sets = [_random_setup(s, n)[0] for s, n in ((4, 900), (5, 1500), (6, 30))]
    cols = [np.random.default_rng(k).uniform(0, 1, size=(len(p), 3)) for k, p in enumerate(sets)]
    N = max(len(p) for p in sets)
    pad = np.zeros((3, N, 3))
    cpad = np.zeros((3, N, 3))
    valid = np.zeros((3, N), dtype=bool)
    for b, (p, c) in enumerate(zip(sets, cols)):
        pad[b, : len(p)], cpad[b, : len(p)], valid[b, : len(p)] = p, c, True
    pad[0, 900:] = 0.0  # padding at the origin would win pixels if it were not masked
    d, t, i = geometry.joint_projection(torch.tensor(pad), torch.tensor(cpad), K, torch.tensor(E), 32, 32, 5,
                                        valid=torch.tensor(valid))
    dl, tl, il = geometry.joint_projection([torch.tensor(p) for p in sets], [torch.tensor(c) for c in cols],
                                           K, torch.tensor(E), 32, 32, 5)
    assert torch.equal(d, dl) and torch.equal(t, tl) and torch.equal(i, il)
    for b, (p, c) in enumerate(zip(sets, cols)):
        d_np, i_np = projection.project_points(p, K, E, 32, 32, 5)
        assert np.array_equal(d[b].numpy(), d_np) and np.array_equal(i[b].numpy(), i_np)
        c8 = np.round(np.clip(c, 0, 1) * 255).astype(np.uint8)
        assert np.array_equal(t[b].numpy(), projection.gather(i_np, c8))


def test_joint_projection_empty_and_bad_input():
    K = camera.intrinsics(16)
    E = torch.tensor(camera.fixed_views())
    d, t, i = geometry.joint_projection(torch.zeros(2, 0, 3), torch.zeros(2, 0, 3, dtype=torch.uint8), K, E, 16, 16)
    assert d.shape == (2, 8, 16, 16) and (d == 0).all() and (i == -1).all() and (t == 0).all()
    d, _, i = geometry.joint_projection(torch.zeros(1, 5, 3), None, K, E, 16, 16, valid=torch.zeros(1, 5, dtype=bool))
    assert (i == -1).all()
    with pytest.raises(ValueError, match="points must be"):
        geometry.joint_projection(torch.zeros(1, 5, 2), None, K, E, 16, 16)
    with pytest.raises(ValueError, match="U must be"):
        geometry.joint_projection(torch.zeros(1, 5, 3), None, K, E, 16, 16, U=0)
    with pytest.raises(ValueError, match="extrinsics must be"):
        geometry.joint_projection(torch.zeros(1, 5, 3), None, K, E[0], 16, 16)
    with pytest.raises(ValueError, match="valid must be"):
        geometry.joint_projection(torch.zeros(1, 5, 3), None, K, E, 16, 16, valid=torch.ones(1, 4, dtype=bool))
    with pytest.raises(ValueError, match="colors must match"):
        geometry.joint_projection(torch.zeros(1, 5, 3), torch.zeros(1, 4, 3), K, E, 16, 16)


def test_joint_texture_shape_mapping_layout():
    B, H, W = 2, 4, 5
    coord = torch.randn(B, 3, H, W)
    rgb = torch.randint(0, 256, (B, 3, H, W), dtype=torch.uint8)
    mask = torch.rand(B, H, W) > 0.5
    pts, cols, valid = geometry.joint_texture_shape_mapping(coord, rgb, mask)
    assert pts.shape == (B, H * W, 3) and cols.dtype == torch.uint8 and valid.shape == (B, H * W)
    b, v, u = 1, 2, 3
    assert torch.equal(pts[b, v * W + u], coord[b, :, v, u])
    assert torch.equal(cols[b, v * W + u], rgb[b, :, v, u])
    assert valid[b, v * W + u] == mask[b, v, u]
    _, colsf, _ = geometry.joint_texture_shape_mapping(coord, rgb.float() / 255.0, mask)
    assert torch.equal(colsf, cols)
    with pytest.raises(ValueError, match="mask must be"):
        geometry.joint_texture_shape_mapping(coord, rgb, mask.float())


def test_mapping_and_projection_of_gt_coords_reproduce_the_views(tmp_path):
    """The ground-truth coordinate image of an input view, mapped and projected:
    back into its own input view it gives the silhouette and one point per pixel exactly;
    into the fixed views it lies on the visible surface where it is the visible part."""
    folder = make_fake_build(tmp_path / "b", n_models=4, views=2, res=32)
    rows = ModelRows(folder)
    K, E = rows.K, rows.view_extrinsic
    for i in range(len(rows)):
        r = rows[i]
        coord = torch.from_numpy(r["coord"].astype(np.float32)).permute(0, 3, 1, 2)
        rgb = torch.from_numpy(r["rgb"]).permute(0, 3, 1, 2)
        mask = torch.from_numpy(r["mask"])
        pts, cols, valid = geometry.joint_texture_shape_mapping(coord, rgb, mask)
        for v in range(2):
            Ein = torch.from_numpy(r["in_extrinsic"][v : v + 1].astype(np.float64))
            d, t, idx = geometry.joint_projection(pts[v : v + 1], cols[v : v + 1], K, Ein, 32, 32, 5,
                                                  valid[v : v + 1])
            own = np.where(r["mask"][v].ravel(), np.arange(32 * 32), -1).reshape(32, 32)
            assert np.array_equal(idx[0, 0].numpy(), own)
            assert np.array_equal(t[0, 0].numpy()[r["mask"][v]], r["rgb"][v][r["mask"][v]])
        d, t, idx = geometry.joint_projection(pts, cols, K, E, 32, 32, 5, valid)
        gt = r["view_depth"][None]
        both = (d.numpy() > 0) & (gt > 0)
        diff = (d.numpy() - gt)[both]
        assert both.sum() > 200
        # partial points never lie in front of the visible surface (beyond GT see-through)
        assert (diff < -0.03).mean() < 0.06
        # a good share is the visible surface itself, and there it agrees closely
        close = np.abs(diff) < 0.03
        assert close.mean() > 0.4
        assert np.abs(diff[close]).mean() < 0.02
        # (almost) nothing lands outside the object's silhouette in a fixed view
        assert ((d.numpy() > 0) & (gt == 0)).sum() / (d.numpy() > 0).sum() < 0.06


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_joint_projection_on_cuda_equals_cpu():
    P, E = _random_setup(7, 20000)
    K = camera.intrinsics(64)
    cols = torch.randint(0, 256, (len(P), 3), dtype=torch.uint8)
    cpu = geometry.joint_projection(torch.tensor(P), cols, K, torch.tensor(E), 64, 64, 5)
    gpu = geometry.joint_projection(torch.tensor(P).cuda(), cols.cuda(), K, torch.tensor(E), 64, 64, 5)
    for a, b in zip(cpu, gpu):
        assert torch.equal(a, b.cpu())
