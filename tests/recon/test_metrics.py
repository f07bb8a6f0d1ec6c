"""Chamfer, F-score and ICP against hand-computed values and brute-force references."""

import math
import subprocess
import sys

import numpy as np
import pytest

from recon.ops import metrics

# gt: two points; pred: two points just off them and one stray point.
GT = np.array([[0, 0, 0], [1, 0, 0]], np.float64)
PRED = np.array([[0, 0, 0.003], [1, 0, 0.009], [0, 3, 0]], np.float64)
# pred -> gt distances: 0.003, 0.009, 3 (the stray point's nearest gt is the origin)
# gt -> pred distances: 0.003, 0.009
# chamfer = 100 * ((0.003 + 0.009 + 3) / 3 + (0.003 + 0.009) / 2) = 100 * (1.004 + 0.006) = 101.0
# squared = (9e-6 + 8.1e-5 + 9) / 3 + (9e-6 + 8.1e-5) / 2 = 3.00003 + 0.000045 = 3.000075
# F@0.005: precision 1/3, recall 1/2 -> 2 (1/6) / (5/6) = 0.4
# F@0.01: precision 2/3, recall 1 -> 2 (2/3) / (5/3) = 0.8
# F@0.002: precision 0, recall 0 -> 0
# F@0.009: strict "< t": 0.009 does not count -> same as F@0.005 = 0.4


def brute_nn(a, b):
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min(axis=1)


def test_hand_computed_chamfer_and_fscore():
    assert metrics.chamfer(PRED, GT) == pytest.approx(101.0, abs=1e-9)
    assert metrics.chamfer_squared(PRED, GT) == pytest.approx(3.000075, abs=1e-12)
    f = metrics.fscore(PRED, GT, thresholds=(0.002, 0.005, 0.009, 0.01))
    assert f == pytest.approx({0.002: 0.0, 0.005: 0.4, 0.009: 0.4, 0.01: 0.8})
    np.testing.assert_allclose(metrics.nn_distances(PRED, GT), [0.003, 0.009, 3.0])
    # chamfer is symmetric in its two terms
    assert metrics.chamfer(GT, PRED) == pytest.approx(101.0, abs=1e-9)
    # extra columns (rgb) are ignored
    assert metrics.chamfer(np.hstack([PRED, np.ones((3, 3))]), GT) == pytest.approx(101.0, abs=1e-9)


def test_identical_clouds():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(500, 3))
    assert metrics.chamfer(a, a) == 0.0
    assert all(v == 1.0 for v in metrics.fscore(a, a).values())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kdtree_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.5, 0.5, size=(700, 3)).astype(np.float32)
    b = rng.normal(scale=0.2, size=(400, 3))
    dab, dba = brute_nn(a.astype(np.float64), b), brute_nn(b, a.astype(np.float64))
    np.testing.assert_allclose(metrics.nn_distances(a, b), dab, rtol=1e-12, atol=1e-15)
    assert metrics.chamfer(a, b) == pytest.approx(100 * (dab.mean() + dba.mean()), rel=1e-12)
    assert metrics.chamfer_squared(a, b) == pytest.approx((dab**2).mean() + (dba**2).mean(), rel=1e-12)
    for t, f in metrics.fscore(a, b, thresholds=(0.01, 0.05, 0.1)).items():
        p, r = (dab < t).mean(), (dba < t).mean()
        assert f == pytest.approx(0.0 if p + r == 0 else 2 * p * r / (p + r), rel=1e-12)


def rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = math.radians(degrees)
    Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * Kx + (1 - math.cos(a)) * Kx @ Kx


def lumpy_cloud(n, seed):
    """Points on a non-symmetric surface: an ellipsoid with two small spheres stuck to it."""
    rng = np.random.default_rng(seed)

    def shell(m, radii, centre):
        d = rng.normal(size=(m, 3))
        return d / np.linalg.norm(d, axis=1, keepdims=True) * radii + centre

    return np.concatenate([
        shell(n // 2, [0.3, 0.15, 0.08], [0, 0, 0]),
        shell(n // 4, 0.06, [0.22, 0.12, 0.0]),
        shell(n - n // 2 - n // 4, 0.05, [-0.1, -0.05, 0.1]),
    ])


@pytest.mark.parametrize("n,sample", [(5000, 6000), (5000, None)])
def test_icp_recovers_known_motion(n, sample):
    target = lumpy_cloud(n, 0)
    R_true = rotation([1, 2, 0.5], 10)
    t_true = np.array([0.05, -0.03, 0.02]) / np.linalg.norm([0.05, -0.03, 0.02]) * 0.05
    source = target @ R_true.T + t_true  # source = motion applied to target
    R, t, aligned = metrics.icp(source, target, sample=sample)
    # ICP must undo the motion: R = R_true^T, t = -R_true^T t_true
    np.testing.assert_allclose(R, R_true.T, atol=1e-3)
    np.testing.assert_allclose(t, -R_true.T @ t_true, atol=1e-3)
    np.testing.assert_allclose(aligned, target, atol=1e-3)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_icp_subsampled_on_dense_clouds():
    """Independent 6000-point samples of two 40k clouds: the motion is still recovered closely."""
    target = lumpy_cloud(40_000, 1)
    R_true = rotation([0, 1, 0], 10)
    t_true = np.array([0.0, 0.0, 0.05])
    source = lumpy_cloud(40_000, 2) @ R_true.T + t_true  # another sample of the same shape
    R, t, aligned = metrics.icp(source, target)
    np.testing.assert_allclose(R, R_true.T, atol=1e-2)
    np.testing.assert_allclose(t, -R_true.T @ t_true, atol=2e-3)
    assert metrics.chamfer(aligned, target) < 0.5 * metrics.chamfer(source, target)


def test_kabsch_never_reflects():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, 3))
    b = a * [1, 1, -1]  # a mirror image: the best proper rotation, not the reflection
    R, _ = metrics._kabsch(a, b)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_evaluate_cloud():
    target = lumpy_cloud(3000, 4)
    pred = target @ rotation([0, 0, 1], 8).T + [0.03, 0, 0]
    out = metrics.evaluate_cloud(pred, target)
    for key in ("cd", "cd_icp", "cd_sq", "cd_sq_icp", "n_pred", "n_gt", "empty_pred"):
        assert key in out
    for t in metrics.FSCORE_THRESHOLDS:
        assert f"f@{t:g}" in out and f"f_icp@{t:g}" in out
    assert out["cd"] == pytest.approx(metrics.chamfer(pred, target))
    assert out["cd_sq"] == pytest.approx(metrics.chamfer_squared(pred, target))
    assert out["f@0.01"] == pytest.approx(metrics.fscore(pred, target)[0.01])
    assert out["cd_icp"] < 1e-6 and out["f_icp@0.005"] == 1.0
    assert out["n_pred"] == 3000 and out["n_gt"] == 3000 and out["empty_pred"] is False
    no = metrics.evaluate_cloud(pred, target, icp=False)
    assert no["cd"] == out["cd"] and math.isnan(no["cd_icp"])


def test_empty_prediction_never_raises():
    gt = lumpy_cloud(100, 5)
    empty = np.zeros((0, 3), np.float32)
    out = metrics.evaluate_cloud(empty, gt)
    assert out["empty_pred"] is True and out["n_pred"] == 0
    assert math.isnan(out["cd"]) and math.isnan(out["cd_icp"]) and math.isnan(out["cd_sq"])
    assert out["f@0.01"] == 0.0 and out["f_icp@0.01"] == 0.0
    assert math.isnan(metrics.chamfer(empty, gt))
    assert metrics.fscore(empty, gt) == {t: 0.0 for t in metrics.FSCORE_THRESHOLDS}
    R, t, aligned = metrics.icp(empty, gt)
    assert aligned.shape == (0, 3) and np.array_equal(R, np.eye(3))


def test_bad_inputs_raise():
    gt = lumpy_cloud(100, 6)
    with pytest.raises(ValueError, match="gt is empty"):
        metrics.evaluate_cloud(gt, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="pred must be"):
        metrics.chamfer(np.zeros((5, 2)), gt)
    bad = gt.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="gt contains non-finite"):
        metrics.chamfer(gt, bad)


def test_evaluate_cloud_scores_a_cloud_aligned_elsewhere():
    """The authors' Pix3D evaluation: one ICP alignment onto 6,000 points of the dense ground
    truth, that aligned cloud scored against the sparse set as well."""
    dense = lumpy_cloud(20000, 11)
    sparse = dense[np.random.default_rng(1).choice(len(dense), 1024, replace=False)]
    pred = lumpy_cloud(3000, 12) + np.array([0.01, -0.02, 0.0])
    aligned = metrics.icp(pred, dense, max_iterations=30, sample=6000)[2]
    out = metrics.evaluate_cloud(pred, sparse, icp_iterations=30, aligned=aligned)
    assert out["cd_icp"] == pytest.approx(metrics.chamfer(aligned, sparse))
    assert out["cd"] == pytest.approx(metrics.chamfer(pred, sparse))
    own = metrics.evaluate_cloud(pred, sparse, icp_iterations=30)  # aligned onto the scored set
    assert own["cd_icp"] != out["cd_icp"]
    assert metrics.evaluate_cloud(pred, dense, icp_iterations=30, aligned=aligned)["cd_icp"] == \
        pytest.approx(metrics.evaluate_cloud(pred, dense, icp_iterations=30)["cd_icp"])


# --- the torch backend and the thread cap -------------------------------------------------------

TOL = 1e-6
#: A short ICP on a subsample (the sampling is exercised, the test stays fast).
ICP_OPTIONS = {"icp_iterations": 15, "icp_sample": 1500}


def _clouds():
    """(name, pred, gt) pairs: random and structured clouds with rgb columns, and an empty prediction."""
    rng = np.random.default_rng(20)
    rand_p = np.hstack([rng.uniform(-0.5, 0.5, (2000, 3)), rng.uniform(0, 1, (2000, 3))])
    rand_g = np.hstack([rng.normal(scale=0.2, size=(2000, 3)), rng.uniform(0, 1, (2000, 3))])
    gt = lumpy_cloud(2500, 21)
    pred = lumpy_cloud(2200, 22) @ rotation([1, 0, 2], 6).T + [0.02, -0.01, 0.0]
    rgb = np.random.default_rng(23).uniform(0, 1, (2500, 3))
    return [("random", rand_p, rand_g),
            ("structured", np.hstack([pred, rgb[:2200]]), np.hstack([gt, rgb])),
            ("empty", np.zeros((0, 6)), np.hstack([gt, rgb]))]


def _assert_figures_close(a, b):
    """Two evaluate_cloud dicts: the same keys, counts equal, every figure within TOL (nan alike)."""
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], float) and math.isnan(a[k]):
            assert math.isnan(b[k]), k
        else:
            assert b[k] == pytest.approx(a[k], abs=TOL), k


def _check_backend(device):
    """Every function on torch ``device`` against the cKDTree path, within TOL."""
    for name, pred, gt in _clouds():
        if len(pred):
            np.testing.assert_allclose(metrics.nn_distances(pred, gt, nn=device),
                                       metrics.nn_distances(pred, gt), rtol=0, atol=TOL, err_msg=name)
            for ref, got in zip(metrics.icp(pred, gt, max_iterations=15, sample=1500),
                                metrics.icp(pred, gt, max_iterations=15, sample=1500, nn=device)):
                np.testing.assert_allclose(got, ref, rtol=0, atol=TOL, err_msg=name)
        for f in (metrics.chamfer, metrics.chamfer_squared):
            ref, got = f(pred, gt), f(pred, gt, nn=device)
            assert (math.isnan(ref) and math.isnan(got)) or got == pytest.approx(ref, abs=TOL), name
        assert metrics.fscore(pred, gt, nn=device) == pytest.approx(metrics.fscore(pred, gt), abs=TOL)
        _assert_figures_close(metrics.evaluate_cloud(pred, gt, **ICP_OPTIONS),
                              metrics.evaluate_cloud(pred, gt, **ICP_OPTIONS, nn=device))
        aligned = metrics.icp(pred, gt, max_iterations=10)[2]
        _assert_figures_close(metrics.evaluate_cloud(pred, gt, aligned=aligned),
                              metrics.evaluate_cloud(pred, gt, aligned=aligned, nn=device))


def test_torch_cpu_matches_kdtree():
    pytest.importorskip("torch")
    _check_backend("cpu")


def _cuda():
    try:
        import torch
    except ImportError:
        return False
    return torch.cuda.is_available()


@pytest.mark.skipif(not _cuda(), reason="no CUDA device")
def test_torch_cuda_matches_kdtree():
    _check_backend("cuda")


def test_torch_chunks_agree(monkeypatch):
    """Distance matrices split into many small chunks give the same distances."""
    pytest.importorskip("torch")
    _, pred, gt = _clouds()[1]
    whole = metrics.nn_distances(pred, gt, nn="cpu")
    monkeypatch.setattr(metrics, "TORCH_CHUNK_BYTES", 8 * len(gt) * 97)  # 97 rows a chunk
    np.testing.assert_array_equal(metrics.nn_distances(pred, gt, nn="cpu"), whole)


def test_set_threads_is_bit_identical():
    for _, pred, gt in _clouds():
        ref = metrics.evaluate_cloud(pred, gt, icp_iterations=20)
        previous = metrics.set_threads(1)
        try:
            one = metrics.evaluate_cloud(pred, gt, icp_iterations=20)
        finally:
            assert metrics.set_threads(previous) == 1
        assert one.keys() == ref.keys()
        for k in ref:
            assert one[k] == ref[k] or (math.isnan(one[k]) and math.isnan(ref[k])), k
    assert metrics.set_threads(None) is None and metrics._workers == -1
    with pytest.raises(ValueError, match="got 0"):
        metrics.set_threads(0)


@pytest.mark.parametrize("bad", ["gpu", "cuda:x", 0])
def test_bad_nn_raises(bad):
    with pytest.raises(ValueError, match=f"got {bad!r}"):
        metrics.chamfer(GT, GT, nn=bad)
    with pytest.raises(ValueError, match="gpu"):
        metrics.evaluate_cloud(GT, GT, nn="gpu")
    with pytest.raises(ValueError, match="gpu"):
        metrics.icp(GT, GT, nn="gpu")


def test_module_imports_without_torch():
    """torch is imported by the torch backend only."""
    code = "import sys; from recon.ops import metrics; metrics.chamfer([[0, 0, 0]], [[1, 0, 0]]); " \
           "assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
