"""The point-cloud renderer: splats, z-test, depth shading, hole filling, colours."""

import numpy as np
import pytest

from common import camera
from common.pointview import GREY, fill_see_through, render_points, splat_offsets

RES = 33
E = camera.look_at((0.0, 0.0, 2.0))


def _pixel(xyz) -> tuple[int, int]:
    uv, _ = camera.project(np.asarray([xyz], dtype=np.float64), camera.intrinsics(RES), E)
    u, v = np.floor(np.reshape(uv, (-1, 2))[0]).astype(int)
    return int(v), int(u)


def test_splat_offsets():
    assert splat_offsets(0) == []
    one = splat_offsets(1)
    assert len(one) == 8 and (0, 0) not in one  # r^2 + r = 2: the full 3 x 3 square
    two = splat_offsets(2)
    assert len(two) == 20 and (2, 2) not in two and (2, 1) in two
    assert splat_offsets([(0, 1), (1, 1)]) == [(0, 1), (1, 1)]
    with pytest.raises(ValueError, match="splat"):
        splat_offsets(-1)


def test_z_test_and_square_splat():
    red_near = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    blue_far = [0.0, 0.0, -0.3, 0.0, 0.0, 1.0]  # behind the red point, on its ray
    v, u = _pixel(red_near[:3])
    for pts in ([red_near, blue_far], [blue_far, red_near]):
        img = render_points(np.array(pts), E, RES, splat=[(0, 1), (1, 0), (1, 1)])
        drawn = np.argwhere((img != 255).any(-1))
        assert sorted(map(tuple, drawn)) == [(v, u), (v, u + 1), (v + 1, u), (v + 1, u + 1)]
        assert (img[drawn[:, 0], drawn[:, 1]] == (255, 0, 0)).all()


def test_grey_uint8_colours_background_and_shading():
    near, far = [0.1, 0.0, 0.3], [-0.1, 0.0, -0.3]
    pn, pf = _pixel(near), _pixel(far)
    img = render_points(np.array([near, far]), E, RES, background=(0, 0, 0))
    g = round(GREY * 255)
    assert tuple(img[pn]) == tuple(img[pf]) == (g, g, g) and (img.reshape(-1, 3).sum(1) > 0).sum() == 2
    cols = np.array([[10, 20, 30], [200, 100, 50]], dtype=np.uint8)
    img = render_points(np.array([near, far]), E, RES, colors=cols)
    assert tuple(img[pn]) == (10, 20, 30) and tuple(img[pf]) == (200, 100, 50)
    # shading: the nearest drawn pixel keeps its colour, the farthest is darkened by 40 %
    white = np.array([near + [1.0, 1.0, 1.0], far + [1.0, 1.0, 1.0]])
    img = render_points(white, E, RES, shade=True)
    assert tuple(img[pn]) == (255, 255, 255) and tuple(img[pf]) == (153, 153, 153)


def test_fill_see_through():
    depth = np.full((5, 5), 2.0, np.float32)
    index = np.arange(25).reshape(5, 5)
    depth[2, 2], index[2, 2] = 0.0, -1  # an empty pixel inside a filled patch
    depth[0, 0] = 2.5  # a pixel seen through the surface: far behind its neighbours
    d, i = fill_see_through(depth, index)
    assert i[2, 2] >= 0 and d[2, 2] == 2.0
    assert i[0, 0] != 0 and d[0, 0] == 2.0
    keep = np.ones((5, 5), bool)
    keep[2, 2] = keep[0, 0] = False
    assert np.array_equal(i[keep], index[keep]) and np.array_equal(d[keep], depth[keep])


def test_bad_arguments():
    with pytest.raises(ValueError, match="points must be"):
        render_points(np.zeros((3, 4)), E)
    with pytest.raises(ValueError, match="extrinsic"):
        render_points(np.zeros((3, 3)), np.eye(3))
    with pytest.raises(ValueError, match="colors"):
        render_points(np.zeros((3, 3)), E, colors=np.zeros((2, 3)))
    assert (render_points(np.zeros((0, 6)), E, 8) == 255).all()
