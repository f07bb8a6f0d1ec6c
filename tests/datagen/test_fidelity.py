"""The ground-truth maps of every real mesh of tests/corpus against an independent (Embree) ray cast.

The targets are docs/DESIGN.md's (``datagen.groundtruth.fidelity.TARGETS``), in the worst view, at 256 px:
every mesh the corpus expects to load must meet all of them (issue 13 asks for 95%).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datagen import camera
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
    return fidelity.check_row(mesh, row, camera.intrinsics(RES), camera.fixed_views())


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
    the centres of their pixels with datagen.camera.project."""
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
