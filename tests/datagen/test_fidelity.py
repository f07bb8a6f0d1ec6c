"""The ground-truth maps of every real mesh of tests/corpus against an independent (Embree) ray cast.

The targets are docs/DESIGN.md's (``datagen.groundtruth.fidelity.TARGETS``), in the worst view, at 256 px:
every mesh the corpus expects to load must meet all of them (issue 13 asks for 95%). The fixed views are
judged by the row's edge rule (``gt.fixed_edges``): by default coverage, 4 x 4 Embree rays per pixel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common import camera
from datagen.build import mesh_for_ref, parse_model_spec
from datagen.groundtruth import GTConfig, fidelity
from datagen.render import RenderConfig, render_model

pytest.importorskip("trimesh.ray.ray_pyembree")
CORPUS = Path(__file__).resolve().parents[1] / "corpus"
RES = 256
# 2 input views and 8 spp keep the run short; the 8 fixed views are always made
CFG = RenderConfig(views=2, spp=8, resolution=RES)


def _loadable():
    if not (CORPUS / "PROVENANCE.yaml").is_file():
        return []
    return [pytest.param(p, id=p.relative_to(CORPUS).as_posix()) for p, e in fidelity.corpus_meshes(CORPUS)
            if e == "load"]


def _figures(path, cfg=CFG):
    mesh = mesh_for_ref(parse_model_spec(str(path)))
    row, _ = render_model(mesh, cfg, seed=7)
    return fidelity.check_row(mesh, row, camera.intrinsics(RES), camera.fixed_views(),
                              fixed_edges=fidelity.fixed_rule(cfg.to_dict()["gt"]))


def test_the_corpus_is_large_enough():
    cases = fidelity.corpus_meshes(CORPUS)
    assert sum(e == "load" for _, e in cases) >= 20
    assert any(e.startswith("refuse") for _, e in cases)


@pytest.mark.parametrize("path", _loadable())
def test_real_mesh_meets_every_target(path):
    f = _figures(path)
    assert fidelity.failed_targets(f) == [], {k: f[k] for k in fidelity.TARGETS}


def test_the_referee_catches_the_plain_projection():
    """The paper's plain projection marks a pixel when any point lands in its footprint: on the
    thin airplane the referee must see its coordinate mask and coordinates miss the targets."""
    f = _figures(CORPUS / "ModelNet40/airplane/train/airplane_0001.off",
                 RenderConfig(views=2, spp=8, resolution=RES, gt=GTConfig(method="paper")))
    missed = fidelity.failed_targets(f)
    assert "coord_mask_iou" in missed and f["coord_mask_iou"] < 0.95


def test_referee_rays_go_through_pixel_centres():
    """The referee's own rays follow the written convention: its hit points project back to
    the centres of their pixels with common.camera.project."""
    import trimesh

    tm = trimesh.creation.icosphere(4, radius=0.4)
    K, E = camera.intrinsics(32), camera.fixed_views()[:2]
    depth, hit, pos = fidelity.reference(tm, K, E, 32)
    assert 0.1 < hit.mean() < 0.9
    for v in range(2):
        uv, z = camera.project(pos[v][hit[v]], K, E[v])
        ys, xs = np.nonzero(hit[v])
        np.testing.assert_allclose(uv, np.stack([xs + 0.5, ys + 0.5], 1), atol=1e-3)
        np.testing.assert_allclose(z, depth[v][hit[v]], atol=1e-6)


def test_referee_coverage_finds_parts_between_pixel_centres(monkeypatch):
    """A rod 0.36 px thick on the boundary of two pixel rows: no centre ray hits it, some of the 4 x 4
    rays of every pixel of both rows do; the triangle-box prefilter casts wherever it must."""
    import trimesh

    tm = trimesh.creation.box(extents=[0.6, 0.012, 0.012])  # along image x, on v = 16 (the principal point)
    K, E = camera.intrinsics(32), camera.look_at((0.0, 0.0, 2.0))[None]
    _, hit, _ = fidelity.reference(tm, K, E, 32)
    cov = fidelity.coverage(tm, K, E, 32, centre_hit=hit)
    assert not hit.any()
    assert list(np.nonzero(cov[0].any(1))[0]) == [15, 16] and (cov[0, 15] == cov[0, 16]).all()
    assert cov[0, 15].sum() == 18  # 0.6 long: 18 pixels at 30 pixels per unit
    sphere = trimesh.creation.icosphere(3, radius=0.3)
    _, s_hit, _ = fidelity.reference(sphere, K, camera.fixed_views()[:2], 32)
    s_cov = fidelity.coverage(sphere, K, camera.fixed_views()[:2], 32, centre_hit=s_hit)
    assert (s_cov >= s_hit).all() and s_cov.sum() > s_hit.sum()
    monkeypatch.setattr(fidelity, "_touched", lambda tri, K, E, res: np.ones((res, res), bool))
    np.testing.assert_array_equal(fidelity.coverage(tm, K, E, 32), cov)
    np.testing.assert_array_equal(fidelity.coverage(sphere, K, camera.fixed_views()[:2], 32), s_cov)


def test_the_referee_judges_the_fixed_views_by_their_rule():
    """A rod half a pixel thick at 64 px: its coverage views meet fixed_mask_iou against the coverage truth;
    judged by coverage, its centre-rule views miss it (and the other way round); depth figures are the
    centre rays' under either rule."""
    import trimesh

    from datagen.mesh.meshdata import Mesh, MeshPart

    box = trimesh.creation.box(extents=[0.9, 0.008, 0.008])
    d = np.array([1.0, 0.35, -0.2])
    box.apply_transform(trimesh.geometry.align_vectors([1.0, 0.0, 0.0], d / np.linalg.norm(d)))
    mesh = Mesh([MeshPart(np.asarray(box.vertices), np.asarray(box.faces, np.int64), name="rod")], source="test")
    K, E = camera.intrinsics(64), camera.fixed_views()
    figs = {}
    for rule in ("coverage", "centre"):
        row, _ = render_model(mesh, RenderConfig(views=2, spp=4, resolution=64, points=2000,
                                                 gt=GTConfig(fixed_edges=rule)), seed=3)
        figs[rule] = {judge: fidelity.check_row(mesh, row, K, E, fixed_edges=judge) for judge in ("coverage", "centre")}
    assert figs["coverage"]["coverage"]["fixed_mask_iou"] >= 0.98
    assert figs["centre"]["centre"]["fixed_mask_iou"] >= 0.98
    assert figs["centre"]["coverage"]["fixed_mask_iou"] < 0.7 and figs["coverage"]["centre"]["fixed_mask_iou"] < 0.7
    for rule in ("coverage", "centre"):
        assert fidelity.failed_targets(figs[rule][rule]) == []
        assert figs[rule]["coverage"]["depth_off_fraction"] == figs[rule]["centre"]["depth_off_fraction"]
    assert fidelity.fixed_rule({"method": "dense"}) == "centre"  # a build before the setting
    assert fidelity.fixed_rule({"method": "dense", "fixed_edges": "coverage"}) == "coverage"
    assert fidelity.fixed_rule({"method": "raycast", "fixed_edges": "coverage"}) == "centre"
    assert fidelity.fixed_rule({"method": "dense", "edge_rays": False, "fixed_edges": "coverage"}) == "centre"
    with pytest.raises(ValueError, match="fixed_edges"):
        fidelity.check_row(mesh, row, K, E, fixed_edges="any")
