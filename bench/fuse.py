"""Benchmark of joint fusion with its outlier filters, and of the Chamfer distance.

Run: ``python bench/fuse.py`` (about 15 s on 2 cores; ``--repeat N`` for more runs).

Scene: 300,000 points on a sphere of radius 0.4 (plus 0.001 Gaussian noise
along the normal) projected with ``datagen.groundtruth.project_points`` (U = 50)
into the 8 fixed views at 256 x 256: ground-truth-like depth maps. The timed
fusion is 8 views -> back-projection -> voting -> box crop -> radius filter.

Baselines (plain implementations of the same algorithms, run in the same
process on the same inputs; their output is checked equal to ours):

* fusion: the voting written as the authors' loops over (own view, other view)
  pairs with homogeneous 4 x N matrices and ``np.where`` index filtering
  per pair, then the radius filter as
  ``cKDTree.query_ball_point(points, r)`` neighbour lists counted in Python
  (single worker);
* Chamfer (two clouds of 100,000 points): ``scipy.spatial.cKDTree`` with
  default build settings and one query thread, trees rebuilt per call.

Then, on a noisy fused sphere with planted outliers, the Chamfer distance
(x100, Euclidean) to 100,000 exact surface points for each filter setting.

The last line is ``ratio=<ours / baseline>`` of the summed fusion and Chamfer
times: below 1 means ours is faster.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from common import camera
from common import projection
from recon.ops import fusion, metrics

RADIUS = 0.4
RES = 256


def sphere_points(n, seed, noise=0.0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    r = RADIUS + (rng.normal(scale=noise, size=(n, 1)) if noise else 0.0)
    return (p * r).astype(np.float32)


def gt_views(n=300_000, seed=0, noise=0.001):
    K = camera.intrinsics(RES)
    E = camera.fixed_views()
    depth, _ = projection.project_points(sphere_points(n, seed, noise), K, E, RES, RES, U=50)
    return depth, K, E


def corrupt(depth, seed=1):
    """Noisy predicted-like maps with planted outliers (all in object units / pixels).

    * depth noise: sigma 0.003 on every foreground pixel;
    * floaters: 0.3 % of background pixels get a random depth in [1.4, 2.6];
    * blobs: 6 patches of 5 x 5 background pixels per view at one random depth
      (dense enough to survive the radius filter, so only voting removes them);
    * spikes: 0.5 % of foreground pixels pulled 0.1 towards the camera (in
      front of the surface, inside every silhouette that sees them).
    """
    rng = np.random.default_rng(seed)
    d = depth.copy()
    V, H, W = d.shape
    fg = d > 0
    d[fg] += rng.normal(scale=0.003, size=int(fg.sum())).astype(np.float32)
    bg_v, bg_y, bg_x = np.nonzero(~fg)
    pick = rng.random(bg_v.size) < 0.003
    d[bg_v[pick], bg_y[pick], bg_x[pick]] = rng.uniform(1.4, 2.6, int(pick.sum()))
    for v in range(V):
        placed = 0
        while placed < 6:
            y, x = rng.integers(0, H - 5), rng.integers(0, W - 5)
            if fg[v, y:y + 5, x:x + 5].any():
                continue
            d[v, y:y + 5, x:x + 5] = rng.uniform(1.7, 2.3)
            placed += 1
    fg_v, fg_y, fg_x = np.nonzero(fg)
    pick = rng.random(fg_v.size) < 0.005
    d[fg_v[pick], fg_y[pick], fg_x[pick]] -= 0.1
    return d


# ----------------------------------------------------------------------------
# plain baselines


def baseline_vote(depth, K, E, threshold=5, start=1):
    """Voting as the authors' loops: per own view i, per other view j, homogeneous matrices."""
    V, H, W = depth.shape
    out = []
    for i in range(V):
        pts, _ = camera.depth_to_points(depth[i], K, E[i])
        votes = np.full(pts.shape[0], start)
        ph = np.vstack([pts.T, np.ones((1, pts.shape[0]))])  # 4 x N
        for j in range(V):
            if j == i:
                continue
            cam = (E[j] @ ph)[:3]
            pix = K @ cam
            u = np.floor(pix[0] / pix[2]).astype(np.int64)
            v = np.floor(pix[1] / pix[2]).astype(np.int64)
            outside = np.where((u < 0) | (u >= W) | (v < 0) | (v >= H) | (pix[2] <= 0))[0]
            votes[outside] += 1
            ids = np.where((u >= 0) & (u < W) & (v >= 0) & (v < H) & (pix[2] > 0))[0]
            ids = ids[np.where(depth[j][v[ids], u[ids]] > 0)[0]]
            votes[ids] += 1
        out.append(pts[votes >= threshold])
    return np.concatenate(out).astype(np.float32)


def baseline_fuse(depth, K, E, radius=0.012, min_neighbors=6, half=0.52):
    pts = baseline_vote(depth, K, E)
    pts = pts[np.all(np.abs(pts) <= half, axis=1)]
    tree = cKDTree(pts)
    lists = tree.query_ball_point(pts, radius)
    counts = np.array([len(nb) for nb in lists]) - 1
    return pts[counts >= min_neighbors]


def baseline_chamfer(a, b):
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return 100.0 * (da.mean() + db.mean())


# ----------------------------------------------------------------------------


def timed(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def sort_rows(p):
    return p[np.lexsort(p.T[::-1])]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per timing (the best is reported)")
    args = ap.parse_args()

    depth, K, E = gt_views()
    n_px = int((depth > 0).sum())
    cfg = fusion.FusionConfig(vote_fallback_min_points=0)  # the baseline has no fallback
    print(f"scene: sphere r={RADIUS}, 300000 points, U=50, 8 views {RES}x{RES}, {n_px} depth pixels")

    t_ours, cloud = timed(lambda: fusion.fuse(depth, None, K, E, cfg), args.repeat)
    t_base, cloud_b = timed(lambda: baseline_fuse(depth, K, E), args.repeat)
    same = cloud.shape == cloud_b.shape and np.array_equal(sort_rows(cloud), sort_rows(cloud_b))
    print(f"fusion vote+box+radius: ours {t_ours:.3f} s, baseline {t_base:.3f} s, "
          f"{cloud.shape[0]} points, same output: {same}")

    a = sphere_points(100_000, 10)
    b = sphere_points(100_000, 11, noise=0.002)
    t_cd, cd = timed(lambda: metrics.chamfer(a, b), args.repeat)
    t_cd_b, cd_b = timed(lambda: baseline_chamfer(a, b), args.repeat)
    print(f"chamfer 100k vs 100k: ours {t_cd:.3f} s, baseline {t_cd_b:.3f} s, "
          f"cd {cd:.6f} vs {cd_b:.6f}")

    # effect of each filter on a noisy fused sphere with planted outliers
    noisy = corrupt(depth)
    gt = sphere_points(100_000, 12)
    off = dict(vote=False, box=False, radius=False)
    settings = {
        "none (direct fusion)": fusion.FusionConfig(**off),
        "vote": fusion.FusionConfig(**{**off, "vote": True}),
        "vote depth-consistent 0.02": fusion.FusionConfig(**{**off, "vote": True, "vote_depth_consistent": True}),
        "box": fusion.FusionConfig(**{**off, "box": True}),
        "radius": fusion.FusionConfig(**{**off, "radius": True}),
        "vote+box+radius (default)": fusion.FusionConfig(),
        "depth-consistent vote+box+radius": fusion.FusionConfig(vote_depth_consistent=True),
    }
    print("filter effect on a noisy sphere with planted outliers "
          "(cd = x100 Euclidean Chamfer to 100k exact surface points; f@0.01):")
    for name, c in settings.items():
        pts = fusion.fuse(noisy, None, K, E, c)
        r = metrics.evaluate_cloud(pts, gt, icp=False)
        far = int((np.abs(np.linalg.norm(pts, axis=1) - RADIUS) > 0.02).sum())
        print(f"  {name:34s} points {pts.shape[0]:7d}  off-surface(>0.02) {far:6d}  "
              f"cd {r['cd']:.4f}  f@0.01 {r['f@0.01']:.4f}")

    ours = t_ours + t_cd
    base = t_base + t_cd_b
    print(f"total: ours {ours:.3f} s, baseline {base:.3f} s (fusion + chamfer)")
    print(f"ratio={ours / base:.3f}")


if __name__ == "__main__":
    main()
