"""The see-through filter: a speck of back surface seen through a gap between front points,
or a hole, takes the point of its neighbour of median depth (:func:`see_through_filter`)."""

from __future__ import annotations

import numpy as np

from common.projection import _numba

#: 8-neighbourhood offsets (dy, dx).
_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def _shifted(a: np.ndarray, dy: int, dx: int, fill) -> np.ndarray:
    """``a`` (V, H, W) shifted so that out[v, y, x] = a[v, y + dy, x + dx] (``fill`` outside)."""
    out = np.full_like(a, fill)
    H, W = a.shape[1:]
    ys, yd = (slice(dy, H), slice(0, H - dy)) if dy >= 0 else (slice(0, H + dy), slice(-dy, H))
    xs, xd = (slice(dx, W), slice(0, W - dx)) if dx >= 0 else (slice(0, W + dx), slice(-dx, W))
    out[:, yd, xd] = a[:, ys, xs]
    return out


def _filter_pass_numpy(depth, index, tolerance, votes):
    """One filter pass in plain numpy; returns (depth, index, n_changed)."""
    nd = np.stack([_shifted(depth, dy, dx, 0) for dy, dx in _NEIGHBOURS], axis=1)  # (V, 8, H, W)
    ni = np.stack([_shifted(index, dy, dx, -1) for dy, dx in _NEIGHBOURS], axis=1)
    valid = nd > 0
    closer = valid & (nd < depth[:, None] - tolerance)
    speck = (depth > 0) & (closer.sum(1) >= votes)
    hole = (depth == 0) & (valid.sum(1) >= votes)
    fix = speck | hole
    n_fix = int(fix.sum())
    if n_fix:
        v, y, x = np.nonzero(fix)
        cand = np.where(valid[v, :, y, x], nd[v, :, y, x], np.inf)  # (n, 8)
        order = np.argsort(cand, axis=1, kind="stable")
        n_valid = np.isfinite(cand).sum(1)
        pick = order[np.arange(len(v)), (n_valid - 1) // 2]
        depth[v, y, x] = nd[v, pick, y, x]
        index[v, y, x] = ni[v, pick, y, x]
    return depth, index, n_fix


# The compiled kernels are module-level functions so that numba's disk cache is
# found again by the next process (see projection.py).
if _numba is not None:
    _DY = np.array([d[0] for d in _NEIGHBOURS], np.int64)
    _DX = np.array([d[1] for d in _NEIGHBOURS], np.int64)

    @_numba.njit(cache=True, nogil=True, parallel=True)
    def _filter_nb(depth, index, tolerance, votes, out_d, out_i):  # pragma: no cover - compiled
        V, H, W = depth.shape
        fixed = np.zeros(V, np.int64)
        for v in _numba.prange(V):  # views are independent
            cd = np.empty(8, np.float32)
            ci = np.empty(8, np.int64)
            n_fix = 0
            for y in range(H):
                for x in range(W):
                    d0 = depth[v, y, x]
                    out_d[v, y, x] = d0
                    out_i[v, y, x] = index[v, y, x]
                    n_valid = 0
                    n_closer = 0
                    for k in range(8):
                        yy = y + _DY[k]
                        xx = x + _DX[k]
                        if yy < 0 or yy >= H or xx < 0 or xx >= W:
                            continue
                        dn = depth[v, yy, xx]
                        if dn > 0:
                            # insertion in ascending depth order (stable: earlier neighbours first)
                            j = n_valid
                            while j > 0 and cd[j - 1] > dn:
                                cd[j] = cd[j - 1]
                                ci[j] = ci[j - 1]
                                j -= 1
                            cd[j] = dn
                            ci[j] = index[v, yy, xx]
                            n_valid += 1
                            if dn < d0 - tolerance:
                                n_closer += 1
                    if (d0 > 0 and n_closer >= votes) or (d0 == 0 and n_valid >= votes):
                        m = (n_valid - 1) // 2
                        out_d[v, y, x] = cd[m]
                        out_i[v, y, x] = ci[m]
                        n_fix += 1
            fixed[v] = n_fix
        return fixed.sum()
else:  # pragma: no cover - exercised where numba is absent
    _filter_nb = None


def see_through_filter(depth: np.ndarray, index: np.ndarray, tolerance: float = 0.01, votes: int = 7,
                       iterations: int = 2, backend: str = "auto") -> tuple[np.ndarray, np.ndarray, int]:
    """Replace see-through specks and fill holes from the 8-neighbourhood.

    Args:
        depth: (V, H, W) float32 camera z, 0 = empty. index: (V, H, W) int64 winning point, -1 = empty.
        backend: "auto" (compiled when numba is available) or "numpy"; both give the same result.
    Returns:
        new depth, new index (the replaced pixels carry the point of their neighbour of median
        depth, so attributes stay gathered from one point) and the number of pixels changed.
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32).copy()
    index = np.ascontiguousarray(index, dtype=np.int64).copy()
    kernel = _filter_nb if backend == "auto" else None
    changed = 0
    for _ in range(iterations):
        if kernel is not None:
            out_d, out_i = np.empty_like(depth), np.empty_like(index)
            n_fix = int(kernel(depth, index, np.float32(tolerance), int(votes), out_d, out_i))
            depth, index = out_d, out_i
        else:
            depth, index, n_fix = _filter_pass_numpy(depth, index, tolerance, votes)
        changed += n_fix
        if n_fix == 0:
            break
    return depth, index, changed
