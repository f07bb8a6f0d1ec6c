"""The coverage rule of the 8 fixed views (``gt.fixed_edges``, docs/DESIGN.md "What a map means at an edge").

A fixed-view pixel is object when any of 4 x 4 rays through it hits (the centres of a 4 x 4 grid of
sub-pixel cells); the input views keep the pixel-centre rule. Checked at 64 px against Mitsuba rays
cast here, on a rod narrower than a pixel and on a procedural lamp.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from common import camera
from datagen.build import mesh_for_ref, parse_model_spec
from datagen.build.planning import _plan_hash
from datagen.groundtruth import GTConfig
from datagen.mesh.meshdata import Mesh, MeshPart
from datagen.mitsuba import MitsubaScene
from datagen.render import RenderConfig, render_model

RES = 64
EIGHT = np.ones((3, 3), bool)  # 8-connectivity
#: 0.008 wide: about half a pixel at the fixed views' distance 2 (a pixel there is 2 / (1.875 * 64) = 0.0167)
ROD_WIDTH = 0.008


def _config(rule: str) -> RenderConfig:
    return RenderConfig(views=2, spp=4, resolution=RES, points=2000, gt=GTConfig(fixed_edges=rule))


def _rod() -> Mesh:
    """A square rod 0.9 long, ROD_WIDTH thick, centred, slanted in every fixed view."""
    box = trimesh.creation.box(extents=[0.9, ROD_WIDTH, ROD_WIDTH])
    d = np.array([1.0, 0.35, -0.2])
    box.apply_transform(trimesh.geometry.align_vectors([1.0, 0.0, 0.0], d / np.linalg.norm(d)))
    return Mesh([MeshPart(np.asarray(box.vertices, np.float64), np.asarray(box.faces, np.int64), name="rod")],
                source="test")


def _subpixel_grid(n: int = 4) -> np.ndarray:
    """(n * n, 2) (x, y) centres of the cells of an n x n grid over a pixel, written out here."""
    return np.array([((i + 0.5) / n, (j + 0.5) / n) for j in range(n) for i in range(n)])


def _mitsuba_coverage(scene, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brute force over every pixel of the views ``E``: (covered (V, H, W), z (V, H, W, 16), hit (V, H, W, 16))."""
    offs = _subpixel_grid()
    m = len(offs)
    v, y, x = (a.ravel() for a in np.meshgrid(np.arange(len(E)), np.arange(RES), np.arange(RES), indexing="ij"))
    z, hit, _, _ = scene.cast_pixels(E, np.repeat(v, m), np.repeat(y, m), np.repeat(x, m),
                                     offsets=np.tile(offs, (len(v), 1)))
    z = z.reshape(len(E), RES, RES, m)
    hit = hit.reshape(len(E), RES, RES, m)
    return hit.any(-1), z, hit


def _input_views(cfg: RenderConfig, seed: int) -> np.ndarray:
    """The input views render_model draws for ``seed`` (float64, as it casts through them)."""
    s_views = int(np.random.SeedSequence(seed).spawn(4)[0].generate_state(1)[0])
    return camera.random_views(cfg.views, s_views, cfg.elevation_range)


@pytest.fixture(scope="module")
def rod():
    mesh = _rod()
    with MitsubaScene(mesh, resolution=RES) as scene:
        rows = {rule: render_model(mesh, _config(rule), seed=3, scene=scene)[0] for rule in ("centre", "coverage")}
        cover = _mitsuba_coverage(scene, camera.fixed_views())
        _, centre_hit, _, _ = scene.ray_cast(camera.fixed_views(), with_part=False)
        in_E = _input_views(_config("coverage"), seed=3)
        np.testing.assert_allclose(rows["coverage"]["in_extrinsic"], in_E, atol=1e-6)
        _, in_hit, _, _ = scene.ray_cast(in_E, with_part=False)
    return {"rows": rows, "cover": cover, "centre_hit": centre_hit, "in_hit": in_hit}


@pytest.fixture(scope="module")
def lamp():
    mesh = mesh_for_ref(parse_model_spec("procedural/lamp/0"))
    with MitsubaScene(mesh, resolution=RES) as scene:
        row, _ = render_model(mesh, _config("coverage"), seed=0, scene=scene)
        cover = _mitsuba_coverage(scene, camera.fixed_views())
        _, centre_hit, _, _ = scene.ray_cast(camera.fixed_views(), with_part=False)
    return {"row": row, "cover": cover, "centre_hit": centre_hit}


def _components(mask: np.ndarray) -> list[int]:
    return [int(ndimage.label(m, structure=EIGHT)[1]) for m in mask]


def test_a_rod_thinner_than_a_pixel_stays_connected(rod):
    """(a) Under coverage the rod is one 8-connected piece in every fixed view; the centre rule
    leaves pieces (and fewer pixels)."""
    cov = rod["rows"]["coverage"]["view_depth"] > 0
    cen = rod["rows"]["centre"]["view_depth"] > 0
    visible = rod["cover"][0].reshape(8, -1).any(1)
    assert visible.all()
    assert _components(cov) == [1] * 8
    n_cov, n_cen = cov.reshape(8, -1).sum(1), cen.reshape(8, -1).sum(1)
    assert (n_cen < n_cov).all()
    assert max(_components(cen)) > 1
    assert (cen <= cov).all()  # coverage only adds pixels whose centre misses


def test_the_input_views_keep_the_pixel_centre_rule(rod):
    """(b) With coverage on, the input views' coordinate mask (and mask) is still the centre-ray hit mask."""
    row = rod["rows"]["coverage"]
    np.testing.assert_array_equal(row["coord_mask"], rod["in_hit"])
    np.testing.assert_array_equal(row["mask"], rod["in_hit"])
    # and the centre rule's fixed views are the centre rays' hits
    np.testing.assert_array_equal(rod["rows"]["centre"]["view_depth"] > 0, rod["centre_hit"])


@pytest.mark.parametrize("case", ["rod", "lamp"])
def test_coverage_pixels_are_the_supersampled_ray_cast(rod, lamp, case):
    """(c) ``view_depth > 0`` is "any of 4 x 4 Mitsuba rays through the pixel hits" (IoU >= 0.98 in
    every view); a covered pixel whose centre misses takes the depth of its hitting ray nearest the centre."""
    data = rod if case == "rod" else lamp
    row = rod["rows"]["coverage"] if case == "rod" else lamp["row"]
    covered, z, hit = data["cover"]
    vd = row["view_depth"]
    filled = vd > 0
    inter = (filled & covered).reshape(8, -1).sum(1)
    union = (filled | covered).reshape(8, -1).sum(1)
    assert (inter / np.maximum(union, 1) >= 0.98).all(), inter / union
    only = filled & covered & ~data["centre_hit"]
    assert only.sum() > 0.05 * filled.sum()  # (rod: over half its pixels, lamp: 7%)
    d2 = ((_subpixel_grid() - 0.5) ** 2).sum(1)
    nearest = np.argmin(np.where(hit[only], d2, np.inf), axis=1)
    np.testing.assert_allclose(vd[only], z[only][np.arange(len(nearest)), nearest], rtol=1e-5)


def test_the_centre_rule_keeps_the_plan_hash_of_earlier_builds():
    """(d) ``gt.fixed_edges: centre`` hashes as a render block without the two keys; coverage does not."""
    block = RenderConfig(views=2, resolution=32).to_dict()
    earlier = {**block, "gt": {k: v for k, v in block["gt"].items() if k not in ("fixed_edges", "coverage_rays")}}
    centre = {**block, "gt": {**block["gt"], "fixed_edges": "centre"}}
    assert block["gt"]["fixed_edges"] == "coverage"
    assert _plan_hash(centre, 0, ["k"]) == _plan_hash(earlier, 0, ["k"])
    assert _plan_hash({**centre, "gt": {**centre["gt"], "coverage_rays": 8}}, 0, ["k"]) == _plan_hash(earlier, 0, ["k"])
    assert _plan_hash(block, 0, ["k"]) != _plan_hash(earlier, 0, ["k"])
    assert _plan_hash({**block, "gt": {**block["gt"], "coverage_rays": 8}}, 0, ["k"]) != _plan_hash(block, 0, ["k"])


def test_pixel_rays_at_offsets():
    """(e) Offsets (0.5, 0.5) are the centre rays; any other offset's ray projects to that point of the pixel."""
    K, E = camera.intrinsics(RES), camera.fixed_views()
    rng = np.random.default_rng(0)
    n = 50
    rows, cols, views = rng.integers(0, RES, n), rng.integers(0, RES, n), rng.integers(0, 8, n)
    o, d = camera.pixel_rays_at(E, K, rows, cols, views)
    o_c, d_c = camera.pixel_rays_at(E, K, rows, cols, views, offsets=np.full((n, 2), 0.5))
    np.testing.assert_array_equal(o_c, o)
    np.testing.assert_array_equal(d_c, d)
    offs = rng.uniform(0, 1, (n, 2))
    o_s, d_s = camera.pixel_rays_at(E, K, rows, cols, views, offsets=offs)
    for i in range(n):
        uv, z = camera.project((o_s[i] + 2.0 * d_s[i])[None], K, E[views[i]])
        np.testing.assert_allclose(uv[0], [cols[i] + offs[i, 0], rows[i] + offs[i, 1]], atol=1e-9)
        assert z[0] > 0
