"""Mitsuba rendering: camera alignment, exact ray casts, silhouettes, colours, variant choice."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from common import camera
from datagen import mitsuba as mr
from datagen.mesh.meshdata import Mesh, MeshPart

VARIANTS = ["scalar_rgb", "llvm_ad_rgb"]


@pytest.fixture(params=VARIANTS)
def variant(request, monkeypatch):
    """Set each available variant in turn (llvm_ad_rgb only where the probe finds it)."""
    monkeypatch.delenv(mr.VARIANT_ENV, raising=False)
    name = request.param
    if name != "scalar_rgb" and mr.select_variant() != name:
        pytest.skip(f"{name} is not usable here: {mr.variant_info()['reason']}")
    assert mr.select_variant(name) == name
    return name


def tm_mesh(*meshes, colors=None) -> Mesh:
    """Mesh with one part per trimesh mesh."""
    parts = []
    for k, m in enumerate(meshes):
        part = MeshPart(np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64), name=f"p{k}")
        if colors is not None:
            part.color = np.asarray(colors[k], np.float32)
        parts.append(part)
    return Mesh(parts, source="test")


def sphere(radius, center=(0.0, 0.0, 0.0), subdivisions=3):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    s.apply_translation(center)
    return s


def rolled(E: np.ndarray, degrees: float) -> np.ndarray:
    """A world-to-camera matrix rolled about its optical axis (not a look_at camera)."""
    a = np.radians(degrees)
    Rz = np.eye(4)
    Rz[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return Rz @ E


# ----------------------------------------------------------------- camera alignment


def test_small_sphere_centroid_matches_opencv_projection(variant):
    res = 192  # the disk is about 9 px across; its quantised centroid is good to about 0.1 px
    center = np.array([0.15, -0.1, 0.05])
    scene = mr.MitsubaScene(tm_mesh(sphere(0.05, center, subdivisions=4)), resolution=res)
    E = np.stack(
        [
            camera.look_at((0.6, 0.9, 1.7)),
            rolled(camera.look_at((-1.2, -0.4, 1.5)), 30.0),  # an arbitrary (rolled) extrinsic
            camera.look_at((1.5, 0.2, -1.2)),
        ]
    )
    K = camera.intrinsics(res)
    uv, _ = camera.project(center[None], K, E)
    _, mask = scene.render_rgb(E, spp=16)
    _, hit, _, _ = scene.ray_cast(E)
    for i in range(len(E)):
        expected = uv[i, 0]
        assert np.linalg.norm(expected - [res / 2, res / 2]) > 10  # really off-centre
        for m in (mask[i], hit[i]):
            v, u = np.nonzero(m)
            assert len(u) > 50
            centroid = np.array([u.mean() + 0.5, v.mean() + 0.5])
            assert np.linalg.norm(centroid - expected) < 0.2, (i, centroid, expected)


# ----------------------------------------------------------------- ray cast


def analytic_sphere(E, K, res, r):
    """Camera z, hit mask and signed ray-centre distance minus r, for a sphere at the origin."""
    origin, d = camera.pixel_rays(E, K, res, res)
    b = d @ origin
    c = origin @ origin - r * r
    disc = b * b - c
    s = -b - np.sqrt(np.maximum(disc, 0.0))
    z = s * (d @ E[2, :3])
    closest = np.sqrt(np.maximum(origin @ origin - b * b, 0.0))  # distance of the ray to the centre
    cos_inc = np.sqrt(np.maximum(disc, 0.0)) / r  # cosine of the incidence angle at the hit
    shape = (res, res)
    return z.reshape(shape), (disc > 0).reshape(shape), (closest - r).reshape(shape), cos_inc.reshape(shape)


def test_ray_cast_sphere_known_answer(variant):
    res, r = 96, 0.4
    E = rolled(camera.look_at((0.7, 1.1, 1.5)), 15.0)
    K = camera.intrinsics(res)
    scene = mr.MitsubaScene(tm_mesh(sphere(r, subdivisions=5)), resolution=res)
    depth, hit, pos, part = scene.ray_cast(E[None])
    depth, hit, pos, part = depth[0], hit[0], pos[0], part[0]
    z, disk, gap, cos_inc = analytic_sphere(E, K, res, r)

    # the icosphere is inscribed: its vertices lie on the sphere, its faces at most `sagitta` inside
    ico = sphere(r, subdivisions=5)
    sagitta = r - np.abs(np.einsum("ij,ij->i", ico.face_normals, ico.triangles[:, 0])).min()
    assert 0 < sagitta < 2e-4
    band = np.abs(gap) < 2 * sagitta + 1e-5
    assert (hit == disk)[~band].all()
    assert band.sum() < 0.01 * disk.sum()

    inner = hit & (cos_inc > 0.3)
    assert inner.sum() > 0.85 * disk.sum()
    assert np.abs(depth[inner] - z[inner]).max() < min(1e-3, sagitta / 0.3 + 1e-5)
    radius = np.linalg.norm(pos[hit], axis=1)
    assert np.all(radius <= r + 1e-5) and np.all(radius >= r - sagitta - 1e-5)
    # positions are the back-projection of depth through the pixel centres
    back = camera.coord_image(depth, K, E)
    assert np.abs(back[hit] - pos[hit]).max() < 1e-5
    assert (depth[~hit] == 0).all() and (pos[~hit] == 0).all()
    assert (part[hit] == 0).all() and (part[~hit] == -1).all()
    assert depth.dtype == np.float32 and pos.dtype == np.float32 and part.dtype == np.int16


def test_cast_pixels_equals_the_full_ray_cast_at_those_pixels():
    res = 48
    E = np.stack([camera.look_at((0.7, 1.1, 1.5)), camera.look_at((-1.2, 0.4, -1.4))])
    with mr.MitsubaScene(tm_mesh(sphere(0.4, subdivisions=4)), resolution=res) as scene:
        depth, hit, pos, _ = scene.ray_cast(E, with_part=False)
        rng = np.random.default_rng(0)
        v, y, x = rng.integers(0, 2, 500), rng.integers(0, res, 500), rng.integers(0, res, 500)
        d, h, p, part = scene.cast_pixels(E, v, y, x)
    assert part is None and 0 < h.sum() < len(h)
    np.testing.assert_array_equal(h, hit[v, y, x])
    np.testing.assert_allclose(d, depth[v, y, x], atol=1e-6)
    np.testing.assert_allclose(p, pos[v, y, x], atol=1e-6)


def test_ray_cast_part_index(variant):
    left, right = sphere(0.15, (-0.25, 0, 0)), sphere(0.15, (0.25, 0, 0))
    empty = MeshPart(np.zeros((0, 3)), np.zeros((0, 3), np.int64), name="empty")
    mesh = tm_mesh(left, right)
    mesh.parts.insert(1, empty)  # parts: left, empty, right
    res = 64
    E = camera.look_at((0.0, 0.0, 2.0))  # image right is world +x
    _, hit, pos, part = mr.MitsubaScene(mesh, resolution=res).ray_cast(E[None])
    assert set(np.unique(part).tolist()) == {-1, 0, 2}
    assert (part[hit] >= 0).all()
    assert (pos[0][part[0] == 0][:, 0] < 0).all() and (pos[0][part[0] == 2][:, 0] > 0).all()
    assert (part[0][:, : res // 2] != 2).all() and (part[0][:, res // 2 :] != 0).all()


# ----------------------------------------------------------------- silhouettes


def test_silhouette_matches_ray_cast(variant):
    box = trimesh.creation.box((0.5, 0.35, 0.3))
    plate = trimesh.creation.box((0.7, 0.01, 0.5))  # 0.01 thick
    rod = trimesh.creation.cylinder(radius=0.03, height=0.8, sections=24)  # about 11 px wide
    E = camera.random_views(2, seed=3)
    for shape in (sphere(0.35), box, plate, rod):
        scene = mr.MitsubaScene(tm_mesh(shape), resolution=192)
        _, mask = scene.render_rgb(E)  # default spp
        _, hit, _, _ = scene.ray_cast(E)
        for i in range(len(E)):
            iou = (mask[i] & hit[i]).sum() / (mask[i] | hit[i]).sum()
            assert hit[i].sum() > 30
            assert iou >= 0.98, (shape.bounds.tolist(), i, iou)


# ----------------------------------------------------------------- colours

QUAD_COLORS_SRGB = {  # cell (row, col) in the image, top-left first
    (0, 0): (1.0, 0.0, 0.0),
    (0, 1): (0.0, 1.0, 0.0),
    (1, 0): (0.0, 0.0, 1.0),
    (1, 1): (1.0, 1.0, 1.0),
}
HALF = 0.3


def quad_cells():
    """Four square cells of the quad z = 0, |x|, |y| <= HALF: {(row, col): (vertices, faces, uv)}.

    Row 0 is the top of the image for a camera on +z with up +y (world y up).
    """
    cells = {}
    for (row, col) in QUAD_COLORS_SRGB:
        x0 = -HALF + col * HALF
        y1 = HALF - row * HALF
        v = np.array([[x0, y1 - HALF, 0], [x0 + HALF, y1 - HALF, 0], [x0 + HALF, y1, 0], [x0, y1, 0]], float)
        f = np.array([[0, 1, 2], [0, 2, 3]])
        uv = (v[:, :2] + HALF) / (2 * HALF)  # OBJ: v = 0 at the bottom (y = -HALF)
        cells[row, col] = (v, f, uv)
    return cells


def textured_quad(levels=None) -> Mesh:
    """One part, one texture: image quadrants as in QUAD_COLORS_SRGB (row 0 of the image on top)."""
    img = np.zeros((8, 8, 3), np.uint8)
    for (row, col), c in QUAD_COLORS_SRGB.items():
        img[row * 4 : row * 4 + 4, col * 4 : col * 4 + 4] = np.round(np.array(c) * 255)
    if levels is not None:
        img[:] = levels
    cells = quad_cells()
    v = np.concatenate([c[0] for c in cells.values()])
    f = np.concatenate([c[1] + 4 * k for k, c in enumerate(cells.values())])
    uv = np.concatenate([c[2] for c in cells.values()])
    return Mesh([MeshPart(v, f, uv=uv, texture=img, name="tex")])


def vertex_color_quad() -> Mesh:
    cells = quad_cells()
    v = np.concatenate([c[0] for c in cells.values()])
    f = np.concatenate([c[1] + 4 * k for k, c in enumerate(cells.values())])
    vc = np.repeat(np.array([QUAD_COLORS_SRGB[k] for k in cells], np.float32), 4, axis=0)
    return Mesh([MeshPart(v, f, vertex_colors=vc, name="vc")])


def material_quad() -> Mesh:
    return Mesh(
        [
            MeshPart(v, f, color=np.array(QUAD_COLORS_SRGB[k], np.float32), name=f"cell{k}")
            for k, (v, f, _) in quad_cells().items()
        ]
    )


def cell_means(rgb: np.ndarray, res: int) -> dict:
    """Mean sRGB colour of the central pixels of each cell for the camera of head_on()."""
    K = camera.intrinsics(res)
    E = head_on()
    out = {}
    for (row, col) in QUAD_COLORS_SRGB:
        cx = -HALF / 2 + col * HALF
        cy = HALF / 2 - row * HALF
        uv, _ = camera.project(np.array([[cx, cy, 0.0]]), K, E)
        u, v = np.floor(uv[0]).astype(int)
        out[row, col] = rgb[v - 3 : v + 3, u - 3 : u + 3].reshape(-1, 3).astype(float).mean(0)
    return out


def head_on() -> np.ndarray:
    return camera.look_at((0.0, 0.0, 2.0))


def expected_head_on(albedo_srgb) -> np.ndarray:
    """sRGB value of a lone diffuse quad facing the camera: albedo (ambient + E cos / pi)."""
    d = np.asarray(mr.HEADLIGHT_DIRECTION_CAM, float)
    cos = d[2] / np.linalg.norm(d)
    lin = mr.srgb_to_linear(albedo_srgb) * (mr.AMBIENT_RADIANCE + mr.HEADLIGHT_IRRADIANCE * cos / np.pi)
    return mr.linear_to_srgb_u8(lin).astype(float)


@pytest.mark.parametrize("make", [textured_quad, vertex_color_quad, material_quad])
def test_colours_render_where_lit_head_on(variant, make):
    res = 64
    rgb, mask = mr.MitsubaScene(make(), resolution=res).render_rgb(head_on()[None], spp=144)
    means = cell_means(rgb[0], res)
    for cell, c in QUAD_COLORS_SRGB.items():
        got = means[cell]
        want = expected_head_on(c)
        assert np.abs(got - want).max() < 3.5, (make.__name__, cell, got, want)
        if sum(c) == 1:
            assert int(np.argmax(got)) == int(np.argmax(c)), (make.__name__, cell, got)
    # the quad spans the middle of the image
    assert mask[0, res // 2 - 5 : res // 2 + 5, res // 2 - 5 : res // 2 + 5].all()
    assert not mask[0, :3].any()


def test_texture_and_colour_paths_agree_on_gray(variant):
    res = 48
    tex = mr.MitsubaScene(textured_quad(levels=128), resolution=res).render_rgb(head_on()[None], spp=16)[0]
    col = mr.MitsubaScene(
        Mesh([MeshPart(*quad_cells()[0, 0][:2], color=np.full(3, 128 / 255, np.float32))]), resolution=res
    ).render_rgb(head_on()[None], spp=16)[0]
    a = cell_means(tex[0], res)[0, 0]
    b = cell_means(col[0], res)[0, 0]
    assert np.abs(a - b).max() < 2, (a, b)


# ----------------------------------------------------------------- determinism and input checks


def test_same_seed_same_image(variant):
    scene = mr.MitsubaScene(tm_mesh(sphere(0.3), colors=[(0.8, 0.5, 0.2)]), resolution=48)
    E = camera.random_views(2, seed=1)
    a = scene.render_rgb(E, spp=4, seed=7)
    b = scene.render_rgb(E, spp=4, seed=7)
    c = scene.render_rgb(E, spp=4, seed=8)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    assert a[0].dtype == np.uint8 and a[0].shape == (2, 48, 48, 3) and a[1].dtype == bool
    # the bare convenience renders the same thing
    bare = mr.render_rgb_bare(tm_mesh(sphere(0.3), colors=[(0.8, 0.5, 0.2)]), E, resolution=48, spp=4, seed=7)
    assert np.array_equal(bare[0], a[0])


@pytest.mark.parametrize("sampler", [s for s in mr.SAMPLERS if s != "independent"])
def test_every_sampler_is_deterministic_and_differs_from_independent(sampler):
    mesh = tm_mesh(sphere(0.3), colors=[(0.8, 0.5, 0.2)])
    E = camera.random_views(2, seed=1)
    a = mr.render_rgb_bare(mesh, E, resolution=32, spp=16, seed=7, sampler=sampler)
    b = mr.render_rgb_bare(mesh, E, resolution=32, spp=16, seed=7, sampler=sampler)
    ind = mr.render_rgb_bare(mesh, E, resolution=32, spp=16, seed=7, sampler="independent")
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], ind[0])
    # the same silhouette, up to the coverage estimate of edge pixels
    assert (a[1] & ind[1]).sum() / (a[1] | ind[1]).sum() > 0.95
    # the same image, within the noise of 16 samples
    assert abs(float(a[0].mean()) - float(ind[0].mean())) < 2.0


def test_sampler_spp_is_mitsubas_rounding():
    import mitsuba as mi

    mr.select_variant()
    for sampler in mr.SAMPLERS:
        got = [mi.load_dict({"type": sampler, "sample_count": n}).sample_count() for n in range(1, 130)]
        assert got == [mr.sampler_spp(sampler, n) for n in range(1, 130)], sampler


def test_render_config_refuses_a_rounded_sample_count():
    from datagen.render import RenderConfig

    assert RenderConfig(sampler="multijitter", spp=16).spp == 16
    with pytest.raises(ValueError, match="spp 20 with the ldsampler sampler would render 64"):
        RenderConfig(sampler="ldsampler", spp=20)
    with pytest.raises(ValueError, match="unknown sampler 'sobol'"):
        RenderConfig(sampler="sobol")


def test_bad_inputs_raise_clear_errors():
    mr.select_variant("scalar_rgb")
    scene = mr.MitsubaScene(tm_mesh(sphere(0.3)), resolution=16)
    with pytest.raises(ValueError, match=r"extrinsics must be \(V, 4, 4\)"):
        scene.ray_cast(np.eye(3))
    with pytest.raises(ValueError, match="not orthonormal"):
        scene.render_rgb(2 * np.eye(4)[None])
    bad = MeshPart(np.zeros((3, 3)), np.array([[0, 1, 2]]), texture=np.zeros((2, 2, 3), np.uint8), name="t")
    with pytest.raises(ValueError, match="texture but no uv"):
        mr.MitsubaScene(Mesh([bad]), resolution=16)
    bad = MeshPart(np.zeros((3, 3)), np.array([[0, 1, 3]]), name="f")
    with pytest.raises(ValueError, match="face indices"):
        mr.MitsubaScene(Mesh([bad]), resolution=16)
    with pytest.raises(ValueError, match="no part has faces"):
        mr.MitsubaScene(Mesh([MeshPart(np.zeros((0, 3)), np.zeros((0, 3), int))]), resolution=16)
    with pytest.raises(ValueError, match="prefer='nope'"):
        mr.select_variant("nope")


# ----------------------------------------------------------------- variant selection


def _child(code: str, **env) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k != mr.VARIANT_ENV}
    full.update(env)
    return subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=180)


SELECT_CODE = (
    "import json, numpy as np, trimesh\n"
    "from datagen import mitsuba as mr\n"
    "from datagen.mesh.meshdata import Mesh, MeshPart\n"
    "v = mr.select_variant()\n"
    "s = trimesh.creation.icosphere(2, 0.3)\n"
    "rgb, mask = mr.render_rgb_bare(Mesh([MeshPart(s.vertices, s.faces)]), "
    "np.eye(4)[None] @ np.array([[1,0,0,0],[0,1,0,0],[0,0,1,2.0],[0,0,0,1]]), resolution=16, spp=2)\n"
    "print(json.dumps({**mr.variant_info(), 'mask': int(mask.sum())}))\n"
)


def test_probe_runs_in_a_child_and_reports():
    assert mr.probe_variant("scalar_rgb") is True
    llvm = mr.probe_variant("llvm_ad_rgb")  # whatever happens in the child, this process lives
    assert isinstance(llvm, bool)
    assert mr.probe_variant("llvm_ad_rgb", libllvm_path="/nonexistent/libLLVM.so") is False
    assert mr.select_variant() in ("scalar_rgb", "llvm_ad_rgb")
    info = mr.variant_info()
    assert set(info) >= {"variant", "reason", "libllvm_path", "mitsuba_version"}


def test_environment_variable_is_honoured(tmp_path):
    res = _child(SELECT_CODE, DATAGEN_MITSUBA_VARIANT="scalar_rgb", DATAGEN_CACHE_DIR=str(tmp_path))
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout.strip().splitlines()[-1])
    assert info["variant"] == "scalar_rgb" and mr.VARIANT_ENV in info["reason"]
    assert info["mask"] > 0
    assert not list(tmp_path.iterdir())  # a forced choice needs no probe and writes no cache
    res = _child(SELECT_CODE, DATAGEN_MITSUBA_VARIANT="bogus_rgb", DATAGEN_CACHE_DIR=str(tmp_path))
    assert res.returncode != 0 and "DATAGEN_MITSUBA_VARIANT='bogus_rgb'" in res.stderr


def test_broken_default_libllvm_falls_back_to_a_working_one(tmp_path):
    """With DRJIT_LIBLLVM_PATH at a library that aborts (or is missing), the choice survives and is cached."""
    broken = "/usr/lib/x86_64-linux-gnu/libLLVM-15.so"
    if not os.path.exists(broken):
        broken = "/nonexistent/libLLVM.so"
    env = {"DRJIT_LIBLLVM_PATH": broken, "DATAGEN_CACHE_DIR": str(tmp_path)}
    first = _child(SELECT_CODE, **env)
    assert first.returncode == 0, first.stderr[-2000:]
    info = json.loads(first.stdout.strip().splitlines()[-1])
    assert info["mask"] > 0
    if mr.libllvm_candidates() and mr.probe_variant("llvm_ad_rgb", libllvm_path=mr.libllvm_candidates()[0]):
        assert info["variant"] == "llvm_ad_rgb" and info["libllvm_path"] in mr.libllvm_candidates()
    else:
        assert info["variant"] == "scalar_rgb" and "fallback" in info["reason"]
    assert len(list(tmp_path.iterdir())) == 1
    second = _child(SELECT_CODE, **env)
    assert second.returncode == 0, second.stderr[-2000:]
    again = json.loads(second.stdout.strip().splitlines()[-1])
    assert again["variant"] == info["variant"] and again["reason"].endswith("(cached)")


# ----------------------------------------------------------------- long-run checks (pytest -m slow -s)


def benchmark_mesh(seed: int = 0, subdivisions: int = 4) -> Mesh:
    """Two bumpy icospheres (10,240 faces at subdivisions 4): one textured, one plain colour."""
    rng = np.random.default_rng(seed)
    parts = []
    for k, c in enumerate([(-0.18, 0.0, 0.0), (0.2, 0.05, 0.0)]):
        s = sphere(0.2, c, subdivisions=subdivisions)
        v = np.asarray(s.vertices) * (1 + 0.05 * np.sin(7 * np.asarray(s.vertices)[:, :1]))
        if k == 0:
            tex = (rng.random((64, 64, 3)) * 255).astype(np.uint8)
            parts.append(MeshPart(v, np.asarray(s.faces), uv=v[:, :2] + 0.5, texture=tex, name="tex"))
        else:
            parts.append(MeshPart(v, np.asarray(s.faces), color=np.array([0.8, 0.3, 0.2], np.float32), name="red"))
    return Mesh(parts, source=f"benchmark-{seed}")


@pytest.mark.slow
@pytest.mark.parametrize("close", [False, True])
def test_long_run_memory_is_bounded(variant, close):
    import psutil

    proc = psutil.Process()
    E = camera.random_views(8, seed=0)
    rss = []
    for k in range(60):
        scene = mr.MitsubaScene(benchmark_mesh(k, subdivisions=3), resolution=64)
        scene.render_rgb(E, spp=4)
        scene.ray_cast(E)
        if close:
            scene.close()
        del scene
        rss.append(proc.memory_info().rss / 2**20)
    growth = rss[-1] - rss[9]
    print(f"\n{variant} close={close}: RSS {rss[0]:.0f} -> {rss[9]:.0f} (scene 10) -> {rss[-1]:.0f} MiB (scene 60)")
    assert growth < 20, rss


@pytest.mark.slow
def test_render_timings(variant):
    import time

    mesh = benchmark_mesh(0)
    assert mesh.n_faces == 10240
    E = camera.random_views(8, seed=0)
    t = time.perf_counter()
    scene = mr.MitsubaScene(mesh, resolution=256)
    times = {"build": time.perf_counter() - t}
    scene.render_rgb(E[:1], spp=1)  # compile kernels once
    scene.ray_cast(E[:1])
    for spp in (16, 64):
        t = time.perf_counter()
        scene.render_rgb(E, spp=spp)
        times[f"render_rgb 8 views spp {spp}"] = time.perf_counter() - t
    t = time.perf_counter()
    mr.render_rgb_bare(mesh, E, resolution=256, spp=16)
    times["render_rgb_bare 8 views spp 16"] = time.perf_counter() - t
    t = time.perf_counter()
    scene.ray_cast(E)
    times["ray_cast 8 views"] = time.perf_counter() - t
    print(f"\n{variant}, 256 x 256, {mesh.n_faces} faces: " + ", ".join(f"{k} {v:.2f} s" for k, v in times.items()))


def test_close_releases_the_scenes_kernels(monkeypatch):
    """A closed scene leaves no compiled kernels in memory: the next scene's render
    takes them from Dr.Jit's disk cache (without the flush, from memory)."""
    monkeypatch.delenv(mr.VARIANT_ENV, raising=False)
    if mr.select_variant() != "llvm_ad_rgb":
        pytest.skip("the kernel cache exists on the LLVM variant only")
    import drjit as dr

    mesh = tm_mesh(sphere(0.3), colors=[(0.8, 0.5, 0.2)])
    E = camera.random_views(1, seed=2)

    def render_kernels(close):
        scene = mr.MitsubaScene(mesh, resolution=16)
        dr.kernel_history_clear()
        scene.render_rgb(E, spp=2, seed=1)
        hist = [k for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT]
        if close:
            scene.close()
        return hist

    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        first = render_kernels(close=False)              # compiled (or from disk), now resident
        warm = render_kernels(close=True)                # the same kernels: from memory, then closed
        cold = render_kernels(close=True)                # after the flush: from disk again
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    # A new scene may also need a kernel of its own (one that differs in a literal), which is
    # compiled or taken from the disk cache depending on what earlier processes left there;
    # the claim is about the kernels all three renders share, matched by their hash.
    resident = {k["hash"] for k in first}
    shared_warm = [k for k in warm if k["hash"] in resident]
    first_use = {}  # a kernel launched twice in one render comes from memory the second time
    for k in cold:
        first_use.setdefault(k["hash"], k)
    shared_cold = [first_use[h] for h in {k["hash"] for k in shared_warm} if h in first_use]
    assert shared_warm and shared_cold
    assert all(k["cache_hit"] and not k["cache_disk"] for k in shared_warm)
    assert all(k["cache_hit"] and k["cache_disk"] for k in shared_cold)
