"""One model rendered completely, checked against Mitsuba ray casts."""

import subprocess
import sys

import numpy as np
import pytest

from common import camera
from datagen import shards
from datagen.build import mesh_for_ref, parse_model_spec
from datagen.mesh import prepare_mesh
from datagen.render import RenderConfig, render_model
from tests import meshfixtures


@pytest.fixture(scope="module")
def chair():
    return mesh_for_ref(parse_model_spec("procedural/chair/0"))


@pytest.fixture(scope="module")
def chair_render(chair):
    # default maps (256 px, 100k points, U = 50, dense GT), checked on every pixel
    cfg = RenderConfig(views=4, spp=36, check_stride=1)
    return render_model(chair, cfg, seed=3)


def test_default_check_sample_estimates_the_full_check(chair, chair_render):
    """The default check casts through 1 / 16 of the pixels; its see-through figures are
    within 0.005 of the figures of every pixel."""
    _, full = chair_render
    _, sample = render_model(chair, RenderConfig(views=4, spp=36), seed=3)
    assert sample["raycast_check_stride"] == RenderConfig().check_stride > 1
    assert full["raycast_check_stride"] == 1
    for name in ("view_depth_vs_raycast", "coord_depth_vs_raycast"):
        assert sample[name]["object_pixels"] < full[name]["object_pixels"] / 8
        assert abs(sample[name]["off_fraction"] - full[name]["off_fraction"]) < 0.005, name


def test_row_schema(chair_render):
    row, stats = chair_render
    H = 256
    assert row["rgb"].shape == (4, H, H, 3) and row["rgb"].dtype == np.uint8
    assert row["mask"].dtype == bool and row["coord_mask"].shape == (4, H, H)
    assert row["coord"].dtype == np.float16 and row["coord"].shape == (4, H, H, 3)
    assert row["view_depth"].shape == (8, H, H) and row["view_depth"].dtype == np.float32
    assert row["view_texture"].shape == (8, H, H, 3)
    assert row["points"].shape == (100_000, 6) and row["points"].dtype == np.float32
    assert row["in_extrinsic"].shape == (4, 4, 4)
    # input views lie on the sphere of radius 2 and look at the origin
    c = camera.camera_centers(row["in_extrinsic"].astype(np.float64))
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 2.0, atol=1e-5)


def test_silhouette_matches_ray_cast(chair_render):
    _, stats = chair_render
    assert stats["silhouette_iou"] >= 0.98


def test_coord_agrees_with_ray_cast_positions(chair_render):
    _, stats = chair_render
    c = stats["coord_vs_raycast"]
    assert c["mean_error"] < c["mean_pixel_footprint"]


def test_see_through_target_per_view(chair_render):
    _, stats = chair_render
    for name in ("view_depth_vs_raycast", "coord_depth_vs_raycast"):
        a = stats[name]
        assert len(a["off_fraction_per_view"]) in (4, 8)
        assert a["off_fraction"] <= 0.02, (name, a)


def test_paper_recipe_is_worse(chair):
    """The plain recipe (100k points, no correction) shows the back through the front far more often."""
    from datagen.groundtruth import GTConfig

    row, stats = render_model(chair, RenderConfig(views=2, spp=4, gt=GTConfig(method="paper")), seed=3)
    _, dense = render_model(chair, RenderConfig(views=2, spp=4), seed=3)
    assert stats["view_depth_vs_raycast"]["off_fraction"] > 2 * dense["view_depth_vs_raycast"]["off_fraction"]


def test_raycast_option_gives_exact_maps(chair):
    from datagen.groundtruth import GTConfig

    row, stats = render_model(chair, RenderConfig(views=2, spp=4, resolution=64, gt=GTConfig(method="raycast")),
                              seed=1)
    assert stats["view_depth_vs_raycast"]["off_fraction"] == 0.0


def test_textured_mesh(tmp_path):
    path = meshfixtures.write_textured_obj(tmp_path)
    mesh = prepare_mesh(path)
    row, stats = render_model(mesh, RenderConfig(views=4, spp=36, resolution=128), seed=0)
    assert stats["silhouette_iou"] >= 0.98
    assert stats["view_depth_vs_raycast"]["off_fraction"] <= 0.02
    # the ground-truth texture carries the texture's colours, not one baked colour
    tex = row["view_texture"][row["view_depth"] > 0]
    assert len(np.unique(tex // 32, axis=0)) >= 3


def test_render_command_writes_folder(tmp_path):
    out = tmp_path / "one"
    r = subprocess.run([sys.executable, "-m", "datagen", "render", "procedural/table/1", "--out", str(out),
                        "--views", "2", "--res", "64", "--spp", "8", "--points", "5000"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (out / "manifest.yaml").exists() and (out / "preview.png").exists()
    m = shards.read_manifest(out)
    assert m["mitsuba"]["variant"] in ("llvm_ad_rgb", "scalar_rgb")
    with shards.open_shard(out / "shard-00000.h5") as f:
        for name in shards.REQUIRED:
            assert name in f, name
        assert f.attrs["K"].shape == (3, 3) and f.attrs["view_extrinsic"].shape == (8, 4, 4)
    from datagen.shards.verify import verify

    assert verify(out) == []


def test_bad_mesh_leaves_no_output(tmp_path):
    bad = tmp_path / "garbage.obj"
    bad.write_bytes(bytes(range(256)) * 10)
    out = tmp_path / "never"
    r = subprocess.run([sys.executable, "-m", "datagen", "render", str(bad), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "garbage.obj" in r.stderr
    assert not out.exists()
    assert not list(tmp_path.glob("never*"))


def test_bad_check_stride_is_refused_before_rendering(tmp_path):
    from datagen import __main__ as cli

    out = tmp_path / "never"
    assert cli.main(["render", "procedural/table/1", "--out", str(out), "--check-stride", "0"]) == 2
    assert not out.exists() and not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="check_stride"):
        RenderConfig.from_dict({"check_stride": 1.5})


def test_datagen_renders_without_torch(tmp_path):
    """datagen imports and renders with torch made unimportable."""
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from datagen import __main__ as cli\n"
        f"rc = cli.main(['render', 'procedural/lamp/0', '--out', {str(tmp_path / 'x')!r}, '--views', '1',"
        " '--res', '32', '--spp', '4', '--points', '1000'])\n"
        "assert 'torch' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
        "sys.exit(rc)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "x" / "shard-00000.h5").exists()


def test_render_defaults_are_said_once():
    """The render command's defaults are RenderConfig's, and the catalogue's default render block
    writes the same settings (data_manifest.yaml lists them for its readers)."""
    from datagen.commands.render import build_parser
    from common.options import from_args
    from datagen.settings import GTConfig, read_render_block
    from datagen.sources import catalogue_entry, load_catalogue

    args = build_parser().parse_args(["procedural/chair/0", "--out", "x"])
    assert from_args(RenderConfig, args, gt=from_args(GTConfig, args)) == RenderConfig()
    cfg, keys = read_render_block(load_catalogue()["defaults"]["render"])
    assert cfg == RenderConfig() and set(keys) == {"shard_size", "seed"}
    assert RenderConfig.from_dict(catalogue_entry("demo")["render"]).sampler == RenderConfig().sampler
