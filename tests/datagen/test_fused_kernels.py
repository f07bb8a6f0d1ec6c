"""The one-pass compiled kernels of surface sampling and of the centred projection give the
bits of their array references (``backend="numpy"``), whatever numba's thread count."""

import numpy as np
import pytest

from common import camera
from common import projection
from datagen.mesh import sample_surface
from datagen.mesh.meshdata import Mesh, MeshPart

numba = pytest.importorskip("numba")


def _mesh(rng) -> Mesh:
    def grid(n, z):
        v = np.concatenate([rng.uniform(-0.5, 0.5, (n, 2)), np.full((n, 1), z)], axis=1)
        f = rng.integers(0, n, (3 * n, 3))
        return v, f

    v, f = grid(40, 0.0)
    # uv inside and outside [0, 1] (the wrap), and one non-finite uv
    uv = rng.uniform(-1.7, 2.3, (40, 2))
    uv[3, 1] = np.nan
    textured = MeshPart(v, f, uv=uv, texture=rng.integers(0, 256, (7, 5, 3), dtype=np.uint8), name="tex")
    v2, f2 = grid(30, 0.2)
    rgba = MeshPart(v2, f2, uv=rng.uniform(0, 1, (30, 2)), texture=rng.integers(0, 256, (4, 9, 4), dtype=np.uint8))
    v3, f3 = grid(25, -0.1)
    coloured = MeshPart(v3, f3, vertex_colors=rng.uniform(-0.1, 1.1, (25, 3)).astype(np.float32))
    v4, f4 = grid(20, 0.3)
    plain = MeshPart(v4, f4, color=np.array([0.2, 0.9, 0.4], np.float32))
    return Mesh([textured, coloured, rgba, plain], source="mem")


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_sampling_equals_numpy(seed):
    mesh = _mesh(np.random.default_rng(seed))
    for n in (0, 1, 5000):
        a = sample_surface(mesh, n, seed)
        b = sample_surface(mesh, n, seed, backend="numpy")
        for x, y in zip(a, b):
            assert x.dtype == y.dtype and x.shape == y.shape
            assert x.tobytes() == y.tobytes()


def test_centred_projection_equal_at_one_and_two_threads_and_to_numpy():
    """Points behind the camera, on its plane (z = 0: the tile's division by zero), outside
    the image, and a count that is not a multiple of the tile."""
    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.5, 0.5, size=(12345, 3))
    K = camera.intrinsics(48)
    E = np.concatenate([camera.fixed_views(), camera.random_views(3, seed=1)])
    R, t = E[0, :3, :3], E[0, :3, 3]
    pts[:7] = (np.array([[0.1, 0.2, 0.0]] * 7) - t) @ R  # camera z of view 0 exactly 0 (up to rounding)
    pts[7:20] *= 40.0  # far outside every image
    ref = projection.project_points_centred(pts, K, E, 48, 48, 7, 0.01, backend="numpy")
    old = numba.get_num_threads()
    try:
        for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(threads)
            got = projection.project_points_centred(pts, K, E, 48, 48, 7, 0.01)
            assert got[0].tobytes() == ref[0].tobytes() and np.array_equal(got[1], ref[1]), threads
    finally:
        numba.set_num_threads(old)
