"""U = 50 point projection of 100,000 points into 8 views at 256 x 256 against a plain z-buffer.

The baseline is the plainest exact per-pixel z-buffer: ``np.minimum.at`` of the
float depth into an (8, 256, 256) buffer (depth only, no index). Ours is
``datagen.groundtruth.project_points`` with U = 50, which also returns the index
of the winning point. Both are timed in the same run (best of ``--repeat``).
Prints both times and, last, ``ratio=<ours / baseline>`` (target: at most 1.5).
"""

import argparse
import time

import numpy as np

from common import camera
from common import projection


def baseline(points, K, E, H, W):
    depth = np.full(len(E) * H * W, np.inf, np.float32)
    for v in range(len(E)):
        cam = points @ E[v, :3, :3].T + E[v, :3, 3]
        z = cam[:, 2]
        u = np.floor(K[0, 0] * cam[:, 0] / z + K[0, 2]).astype(np.int64)
        w = np.floor(K[1, 1] * cam[:, 1] / z + K[1, 2]).astype(np.int64)
        ok = (z > 0) & (u >= 0) & (u < W) & (w >= 0) & (w < H)
        np.minimum.at(depth, (v * H + w[ok]) * W + u[ok], z[ok].astype(np.float32))
    depth[~np.isfinite(depth)] = 0
    return depth.reshape(len(E), H, W)


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--U", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    p = rng.normal(size=(args.points, 3))
    p *= 0.35 / np.linalg.norm(p, axis=1, keepdims=True)
    K = camera.intrinsics(args.res)
    E = camera.fixed_views()
    projection.project_points(p[:10], K, E, args.res, args.res, args.U)  # compile / warm up
    tb, db = best(lambda: baseline(p, K, E, args.res, args.res), args.repeat)
    to, (do, io) = best(lambda: projection.project_points(p, K, E, args.res, args.res, args.U), args.repeat)
    tn, _ = best(lambda: projection.project_points(p, K, E, args.res, args.res, args.U, backend="numpy"),
                 max(1, args.repeat // 2))
    agree = float(np.mean(np.isclose(db, do, atol=1e-6)))
    print(f"{args.points} points, 8 views, {args.res} x {args.res}, U = {args.U}")
    print(f"plain z-buffer (np.minimum.at, depth only): {tb * 1e3:.1f} ms")
    print(f"project_points U={args.U} (depth + index):   {to * 1e3:.1f} ms "
          f"(numpy backend of the same: {tn * 1e3:.1f} ms)")
    print(f"pixels with the same depth: {agree * 100:.3f}%")
    print(f"ratio={to / tb:.3f}")


if __name__ == "__main__":
    main()
