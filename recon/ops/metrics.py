"""Point-cloud metrics: Chamfer distance (two conventions), F-score, ICP alignment.

Conventions (docs/DESIGN.md, "Metrics"):

* :func:`chamfer` is the paper's number: mean **Euclidean** (not squared)
  nearest-neighbour distance from prediction to ground truth, plus the same
  from ground truth to prediction, **times 100** (the authors' code).
* :func:`chamfer_squared` is the other common convention: mean **squared**
  distance both ways, summed, **not scaled** (object units squared). Its
  values are not comparable with :func:`chamfer`; never put both in one column.
* :func:`fscore`: precision = fraction of predicted points closer than ``t``
  (strictly) to the ground truth, recall = fraction of ground-truth points
  closer than ``t`` to the prediction, ``F = 2PR / (P + R)``, 0 when both are 0
  (the authors' thresholds 0.005, 0.008, 0.01, 0.02 in object units).
* :func:`icp`: point-to-point ICP as in the authors' evaluation (taken by them
  from 3D-LMNet: at most 1000 iterations, tolerance 1e-10 on the change of the
  mean error, 6000 random points), aligning the prediction onto the ground truth.
  :func:`evaluate_cloud` aligns onto the set it scores against, or takes a cloud already
  aligned (``aligned``): on Pix3D the authors align each prediction once, onto 6,000 points of
  the dense (40,000-point) ground truth, and score that one cloud against both sets.

All distances are in object units (the normalised frame: bounding-box diagonal 1).
Nearest neighbours have two backends, chosen by the ``nn`` keyword of every function. ``nn=None``
(the default): ``scipy.spatial.cKDTree``, its queries on every core unless :func:`set_threads`
caps them (e.g. one thread in each of several evaluation processes). ``nn`` a torch device string
(``"cpu"``, ``"cuda"``, ``"cuda:1"``): brute force with torch on that device, in float64, in row
chunks of at most ~256 MB of distance matrix, with exact Euclidean distances (differences, not
the matmul expansion); torch is imported only then. Both give the same figures within rounding
(1e-6 or better), the same points sampled for ICP.
"""

from __future__ import annotations

import logging
import re

import numpy as np
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)

#: The authors' F-score thresholds (object units).
FSCORE_THRESHOLDS = (0.005, 0.008, 0.01, 0.02)
#: Scale of :func:`chamfer` (paper convention: x100).
CHAMFER_SCALE = 100.0
#: Bytes of float64 distance matrix per chunk of the torch backend.
TORCH_CHUNK_BYTES = 256 * 2**20

_workers = -1  # threads of every cKDTree query (-1: all cores); set by set_threads
_DEVICE = re.compile(r"(cpu|cuda)(:\d+)?")


def set_threads(n: int | None) -> int | None:
    """Cap the threads of every ``cKDTree`` query of this module (the ``nn=None`` backend).

    Args:
        n: threads, >= 1; None or -1: every core (the default).
    Returns:
        The previous setting (None for every core), e.g. to restore it.
    """
    global _workers
    if n is None or n == -1:
        new = -1
    elif isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1:
        new = int(n)
    else:
        raise ValueError(f"set_threads: n must be an int >= 1, -1 or None, got {n!r}")
    old, _workers = _workers, new
    return None if old == -1 else old


def _check_nn(nn):
    """``nn`` unchanged when None or a torch device string ("cpu", "cuda", "cuda:N"); else raise."""
    if nn is None or (isinstance(nn, str) and _DEVICE.fullmatch(nn)):
        return nn
    raise ValueError(f'nn must be None (cKDTree) or a torch device string such as "cpu", "cuda" or '
                     f'"cuda:1", got {nn!r}')


def _points(x, name) -> np.ndarray:
    """(N, 3) float64 copy-free view of the xyz columns; raise on bad shape or non-finite values."""
    a = np.asarray(x)
    if a.ndim != 2 or a.shape[1] < 3:
        raise ValueError(f"{name} must be (N, 3) (extra columns such as rgb are ignored), got shape {a.shape}")
    a = a[:, :3].astype(np.float64, copy=False)
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains non-finite coordinates")
    return a


def _tree(points) -> cKDTree:
    return cKDTree(points, balanced_tree=False)


def _on_device(points, nn):
    """(M, 3) float64 torch tensor of ``points`` on device ``nn`` (torch imported here)."""
    import torch

    return torch.as_tensor(np.ascontiguousarray(points), dtype=torch.float64, device=nn)


def _index(points, nn):
    """What :func:`_query` searches: a ``cKDTree`` (``nn`` None) or the points on device ``nn``."""
    return _tree(points) if nn is None else _on_device(points, nn)


def _torch_query(a, b):
    """Nearest point of the device tensor ``b`` (M, 3) for each row of ``a`` (numpy (N, 3)).

    Brute force in chunks of rows (at most :data:`TORCH_CHUNK_BYTES` of distances each), exact
    differences (``donot_use_mm_for_euclid_dist``). Returns numpy float64 distances and int64
    indices, (N,) each.
    """
    import torch

    a_t = _on_device(a, b.device)
    rows = max(1, TORCH_CHUNK_BYTES // (8 * b.shape[0]))
    d = torch.empty(a_t.shape[0], dtype=torch.float64, device=b.device)
    idx = torch.empty(a_t.shape[0], dtype=torch.int64, device=b.device)
    for i in range(0, a_t.shape[0], rows):
        dist = torch.cdist(a_t[i:i + rows], b, compute_mode="donot_use_mm_for_euclid_dist")
        d[i:i + rows], idx[i:i + rows] = dist.min(dim=1)
    return d.cpu().numpy(), idx.cpu().numpy()


def _query(index, a):
    """Distances (N,) float64 and indices (N,) of the nearest point of ``index`` for each row of ``a``."""
    if isinstance(index, cKDTree):
        return index.query(a, k=1, workers=_workers)
    return _torch_query(a, index)


def nn_distances(a, b, tree_b: cKDTree | None = None, nn=None) -> np.ndarray:
    """Euclidean distance from each point of ``a`` to its nearest point of ``b``.

    Args:
        a: (N, 3) float. b: (M, 3) float, M >= 1 (extra columns ignored).
        tree_b: optional prebuilt ``cKDTree`` of ``b`` (then ``b`` is not re-read; with ``nn``
            given, the tree's points are searched on the device).
        nn: None (``cKDTree``) or a torch device string (brute force on it, see the module).
    Returns:
        (N,) float64 distances, object units (not squared).
    """
    nn = _check_nn(nn)
    a = _points(a, "a")
    if tree_b is None:
        b = _points(b, "b")
        if b.shape[0] == 0:
            raise ValueError("nn_distances: b is empty")
    if a.shape[0] == 0:
        return np.zeros(0)
    if tree_b is None:
        index = _index(b, nn)
    else:
        index = tree_b if nn is None else _on_device(tree_b.data, nn)
    return _query(index, a)[0]


def _both_ways(pred, gt, nn=None):
    """Distances pred->gt and gt->pred; None for both when pred is empty."""
    nn = _check_nn(nn)
    pred = _points(pred, "pred")
    gt = _points(gt, "gt")
    if gt.shape[0] == 0:
        raise ValueError("gt is empty")
    if pred.shape[0] == 0:
        return None, None
    return nn_distances(pred, gt, nn=nn), nn_distances(gt, pred, nn=nn)


def _chamfer_from(d_pg, d_gp) -> float:
    return CHAMFER_SCALE * (float(d_pg.mean()) + float(d_gp.mean()))


def _chamfer_sq_from(d_pg, d_gp) -> float:
    return float(np.mean(d_pg**2)) + float(np.mean(d_gp**2))


def _fscore_from(d_pg, d_gp, thresholds) -> dict:
    out = {}
    for t in thresholds:
        p = float(np.mean(d_pg < t))
        r = float(np.mean(d_gp < t))
        out[float(t)] = 0.0 if p + r == 0 else 2.0 * p * r / (p + r)
    return out


def chamfer(pred, gt, nn=None) -> float:
    """Paper Chamfer distance: ``100 * (mean_pred min_gt |p - g| + mean_gt min_pred |g - p|)``.

    Euclidean, not squared; object units times 100.

    Args:
        pred: (N, 3) float. gt: (M, 3) float, non-empty (extra columns ignored).
        nn: nearest-neighbour backend: None (``cKDTree``) or a torch device string.
    Returns:
        float; ``nan`` when ``pred`` is empty (a warning is logged).
    """
    d_pg, d_gp = _both_ways(pred, gt, nn)
    if d_pg is None:
        log.warning("chamfer: empty prediction, returning nan")
        return float("nan")
    return _chamfer_from(d_pg, d_gp)


def chamfer_squared(pred, gt, nn=None) -> float:
    """Squared Chamfer distance: ``mean_pred min_gt |p - g|^2 + mean_gt min_pred |g - p|^2``.

    Object units squared, **not** scaled by 100 (unlike :func:`chamfer`). ``nn``: as :func:`chamfer`.

    Returns:
        float; ``nan`` when ``pred`` is empty.
    """
    d_pg, d_gp = _both_ways(pred, gt, nn)
    if d_pg is None:
        log.warning("chamfer_squared: empty prediction, returning nan")
        return float("nan")
    return _chamfer_sq_from(d_pg, d_gp)


def fscore(pred, gt, thresholds=FSCORE_THRESHOLDS, nn=None) -> dict:
    """F-score at each distance threshold.

    Precision: fraction of ``pred`` points with distance to ``gt`` strictly below
    ``t``; recall: fraction of ``gt`` points with distance to ``pred`` below ``t``;
    ``F = 2PR / (P + R)``, 0 when both are 0 (an empty prediction scores 0).
    ``nn``: as :func:`chamfer`.

    Returns:
        dict ``{threshold (float): F (float in [0, 1])}``.
    """
    d_pg, d_gp = _both_ways(pred, gt, nn)
    if d_pg is None:
        return {float(t): 0.0 for t in thresholds}
    return _fscore_from(d_pg, d_gp, thresholds)


def _kabsch(a, b):
    """Rotation R and translation t minimising sum |R a_i + t - b_i|^2 (proper rotation: det R = +1)."""
    ca = a.mean(axis=0)
    cb = b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def icp(source, target, max_iterations=1000, tolerance=1e-10, sample=6000, seed=0, nn=None):
    """Point-to-point ICP aligning ``source`` onto ``target`` (rigid, no scale).

    As the authors' evaluation: at most ``sample`` random points of each cloud
    (seeded), nearest neighbours from ``source`` to ``target``, a Kabsch (SVD)
    step with a reflection guard, stop when the mean nearest-neighbour distance
    changes by less than ``tolerance`` or after ``max_iterations``. The target's
    KD-tree is built once (with ``nn``, the sampled target stays on the device; the
    sampling and the Kabsch step are the same on both backends).

    Args:
        source: (N, 3) float, e.g. the prediction. target: (M, 3) float, e.g. the ground truth.
        max_iterations, tolerance: stopping rule. sample: points used per cloud
            (None: all). seed: seed of the subsampling.
        nn: nearest-neighbour backend: None (``cKDTree``) or a torch device string.

    Returns:
        R: (3, 3) float64 rotation, t: (3,) float64 translation, and
        ``aligned``: (N, 3) float64 ``source @ R.T + t`` (all source points).
        Identity when either cloud has fewer than 3 points.
    """
    nn = _check_nn(nn)
    src = _points(source, "source")
    tgt = _points(target, "target")
    R_tot = np.eye(3)
    t_tot = np.zeros(3)
    if src.shape[0] < 3 or tgt.shape[0] < 3:
        log.warning("icp: fewer than 3 points (source %d, target %d): identity", src.shape[0], tgt.shape[0])
        return R_tot, t_tot, src.copy()
    rng = np.random.default_rng(seed)
    if sample is not None and src.shape[0] > sample:
        src_s = src[rng.choice(src.shape[0], sample, replace=False)]
    else:
        src_s = src
    if sample is not None and tgt.shape[0] > sample:
        tgt_s = tgt[rng.choice(tgt.shape[0], sample, replace=False)]
    else:
        tgt_s = tgt
    index = cKDTree(tgt_s) if nn is None else _on_device(tgt_s, nn)
    cur = src_s.copy()
    prev_error = 0.0
    it = 0
    for it in range(1, int(max_iterations) + 1):
        d, idx = _query(index, cur)
        R, t = _kabsch(cur, tgt_s[idx])
        cur = cur @ R.T + t
        R_tot = R @ R_tot
        t_tot = R @ t_tot + t
        err = float(d.mean())
        if abs(prev_error - err) < tolerance:
            break
        prev_error = err
    log.debug("icp: %d iterations, mean error %.6g", it, prev_error)
    return R_tot, t_tot, src @ R_tot.T + t_tot


_icp_align = icp  # evaluate_cloud's ``icp`` flag shadows the name


def evaluate_cloud(pred, gt, icp=True, thresholds=FSCORE_THRESHOLDS, icp_sample=6000, icp_seed=0,
                   icp_iterations=1000, aligned=None, nn=None) -> dict:
    """All metrics of one predicted cloud against its ground truth.

    Args:
        pred: (N, 3 or 6) float predicted cloud (object frame; rgb ignored).
        gt: (M, 3 or 6) float ground-truth cloud, non-empty.
        icp: also align ``pred`` onto ``gt`` with :func:`icp` and report the aligned figures.
        thresholds: F-score thresholds.
        aligned: the prediction already aligned by :func:`icp` (e.g. onto another, denser
            ground-truth set of the same model, as the authors' evaluation does on Pix3D): its
            figures are the ICP ones, and ``pred`` is not aligned onto ``gt``. None: align
            ``pred`` onto ``gt``.
        nn: nearest-neighbour backend of every figure and of the ICP: None (``cKDTree``) or a
            torch device string (see the module).

    Returns:
        dict with ``cd`` (:func:`chamfer`, x100 Euclidean), ``cd_sq``
        (:func:`chamfer_squared`, unscaled), ``f@<t>`` for each threshold
        (e.g. ``f@0.005``), the same after ICP as ``cd_icp``, ``cd_sq_icp``,
        ``f_icp@<t>`` (nan when ``icp`` is False), ``n_pred``, ``n_gt`` and
        ``empty_pred`` (bool). An empty prediction never raises: its distances
        are nan and its F-scores 0, with ``empty_pred`` True, so that callers can
        count it rather than silently average it.
    """
    nn = _check_nn(nn)
    pred_xyz = _points(pred, "pred")
    gt_xyz = _points(gt, "gt")
    if gt_xyz.shape[0] == 0:
        raise ValueError("evaluate_cloud: gt is empty")
    out = {"n_pred": int(pred_xyz.shape[0]), "n_gt": int(gt_xyz.shape[0]),
           "empty_pred": pred_xyz.shape[0] == 0}
    index_gt = _index(gt_xyz, nn)

    def block(p, suffix):
        if p.shape[0] == 0:
            out["cd" + suffix] = float("nan")
            out["cd_sq" + suffix] = float("nan")
            for t in thresholds:
                out[f"f{suffix}@{t:g}"] = 0.0
            return
        d_pg = _query(index_gt, p)[0]
        d_gp = _query(_index(p, nn), gt_xyz)[0]
        out["cd" + suffix] = _chamfer_from(d_pg, d_gp)
        out["cd_sq" + suffix] = _chamfer_sq_from(d_pg, d_gp)
        for t, f in _fscore_from(d_pg, d_gp, thresholds).items():
            out[f"f{suffix}@{t:g}"] = f

    block(pred_xyz, "")
    if icp and pred_xyz.shape[0] and aligned is not None:
        block(_points(aligned, "aligned"), "_icp")
    elif icp and pred_xyz.shape[0]:
        _, _, aligned = _icp_align(pred_xyz, gt_xyz, max_iterations=icp_iterations, sample=icp_sample,
                                   seed=icp_seed, nn=nn)
        block(aligned, "_icp")
    elif icp:
        block(pred_xyz, "_icp")
    else:
        out["cd_icp"] = float("nan")
        out["cd_sq_icp"] = float("nan")
        for t in thresholds:
            out[f"f_icp@{t:g}"] = float("nan")
    return out
