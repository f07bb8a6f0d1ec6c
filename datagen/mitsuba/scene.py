"""The scene of one mesh (:class:`MitsubaScene`): path-traced RGB views and exact ray casts
through pixel centres, in the project's camera convention."""

from __future__ import annotations

import numpy as np

from common import camera
from ..mesh.meshdata import Mesh
from . import variant as selection
from .meshes import linear_to_srgb_u8, make_mitsuba_mesh
from .samplers import DEFAULT_SAMPLER, check_sampler
from .variant import _ensure_variant, select_variant

#: Radiance of the constant environment (linear, hidden from camera rays).
AMBIENT_RADIANCE = 0.2
#: Irradiance of the headlight (linear); a white surface facing it gets ``E cos / pi``.
HEADLIGHT_IRRADIANCE = 2.2
#: Direction the headlight travels, in OpenCV camera axes: from above-left, behind the camera.
HEADLIGHT_DIRECTION_CAM = (0.6, 0.8, 0.7)
#: Path length of the path tracer (direct light plus one bounce).
MAX_DEPTH = 3


_FROZEN = False


def freeze_long_lived() -> None:
    """Once per process, before its first scene: move every object alive now (the modules of
    numpy, numba, Mitsuba, ... and what the caller holds) out of the cyclic collector's reach
    (``gc.freeze``), so that the collection of each :meth:`MitsubaScene.close` scans only what
    was made since (about 140,000 objects fewer). Frozen objects are still freed when their
    last reference goes; only a reference cycle among them, were it to become garbage later,
    would stay: a bounded, one-time amount, so a long build's memory stays flat
    (``bench/soak.py``). It acts on the whole process, so only the processes datagen runs
    call it (``datagen render`` and the build's workers, :func:`datagen.build.workers.run_shard`),
    never the library functions a caller's own program uses."""
    global _FROZEN
    if not _FROZEN:
        import gc

        _FROZEN = True
        gc.freeze()


def _check_extrinsics(extrinsics) -> np.ndarray:
    E = np.asarray(extrinsics, dtype=np.float64)
    if E.ndim == 2:
        E = E[None]
    if E.ndim != 3 or E.shape[1:] != (4, 4):
        raise ValueError(f"extrinsics must be (V, 4, 4) world-to-camera matrices, got {np.shape(extrinsics)}")
    if not np.isfinite(E).all():
        raise ValueError("extrinsics contain NaN or inf")
    R = E[:, :3, :3]
    err = np.abs(np.einsum("vij,vkj->vik", R, R) - np.eye(3)).max(axis=(1, 2)) if len(E) else np.zeros(0)
    if (err > 1e-4).any():
        bad = int(np.argmax(err))
        raise ValueError(f"extrinsics[{bad}]: rotation part is not orthonormal (max |R R^T - I| = {err[bad]:.2e})")
    return E


def sensor_to_world(extrinsic: np.ndarray) -> np.ndarray:
    """(4, 4) Mitsuba sensor ``to_world`` of an OpenCV world-to-camera matrix.

    Mitsuba's camera looks along +z with +x to the image's left and +y up;
    OpenCV has +x right and +y down, so ``to_world = inv(E) @ diag(-1, -1, 1, 1)``.
    """
    return camera.camera_to_world(extrinsic) @ np.diag([-1.0, -1.0, 1.0, 1.0])


def _light_to_world(extrinsic: np.ndarray) -> np.ndarray:
    """(4, 4) frame whose z axis is the headlight's travel direction in the world for this view."""
    R = np.asarray(extrinsic, dtype=np.float64)[:3, :3]
    d = R.T @ np.asarray(HEADLIGHT_DIRECTION_CAM, dtype=np.float64)
    z = d / np.linalg.norm(d)
    a = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2] = x, y, z
    return M


class MitsubaScene:
    """A Mitsuba scene of one mesh, reused for every view.

    The scene holds one ``mi.Mesh`` per non-empty :class:`MeshPart` (two-sided
    diffuse), a constant environment (hidden from camera rays, so the alpha
    channel is the silhouette), a headlight (directional, fixed relative to the
    camera) and one perspective sensor whose ``to_world`` is updated per view.

    Args:
        mesh: the model, object frame.
        resolution: image width = height in pixels; intrinsics are
            ``common.camera.intrinsics(resolution)``.
        variant: Mitsuba variant; None selects it with :func:`select_variant`.
        sampler: Mitsuba sampler of the RGB views, one of :data:`SAMPLERS` (``bench/image_quality.py``
            measures them).
    """

    def __init__(self, mesh: Mesh, resolution: int = 256, *, variant: str | None = None,
                 sampler: str = DEFAULT_SAMPLER):
        if not isinstance(mesh, Mesh):
            raise TypeError(f"mesh must be a datagen.mesh.meshdata.Mesh, got {type(mesh).__name__}")
        resolution = int(resolution)
        if resolution <= 0:
            raise ValueError(f"resolution must be positive, got {resolution}")
        check_sampler(sampler)
        self.sampler = sampler
        self.variant = select_variant(variant) if variant is not None or selection._STATE is None else selection._STATE["variant"]
        _ensure_variant(self.variant)
        import mitsuba as mi

        self.resolution = resolution
        self.K = camera.intrinsics(resolution)
        fov = float(np.degrees(2.0 * np.arctan(resolution / (2.0 * self.K[0, 0]))))
        scene_dict: dict = {
            "type": "scene",
            "integrator": {"type": "path", "hide_emitters": True, "max_depth": MAX_DEPTH},
            "sensor": {
                "type": "perspective",
                "fov": fov,
                "fov_axis": "x",
                "near_clip": 0.01,
                "far_clip": 1000.0,
                "sampler": {"type": sampler, "sample_count": 16},
                "film": {
                    "type": "hdrfilm",
                    "width": resolution,
                    "height": resolution,
                    "pixel_format": "rgba",
                    "rfilter": {"type": "box"},
                },
            },
            "ambient": {"type": "constant", "radiance": {"type": "rgb", "value": AMBIENT_RADIANCE}},
            "headlight": {
                "type": "directional",
                "direction": [0.0, 0.0, 1.0],
                "irradiance": {"type": "rgb", "value": HEADLIGHT_IRRADIANCE},
            },
        }
        self.part_ids: dict[str, int] = {}
        for k, part in enumerate(mesh.parts):
            if len(np.asarray(part.faces)) == 0:
                continue
            key = f"part_{k:04d}"
            scene_dict[key] = make_mitsuba_mesh(part, key)
            self.part_ids[key] = k
        if not self.part_ids:
            raise ValueError(f"{mesh.source or 'mesh'}: no part has faces")
        self.scene = mi.load_dict(scene_dict)
        self._params = mi.traverse(self.scene)
        self._shapes = [(s, self.part_ids[s.id()]) for s in self.scene.shapes() if s.id() in self.part_ids]
        if len(self._shapes) != len(self.part_ids):
            ids = [s.id() for s in self.scene.shapes()]
            raise RuntimeError(f"scene shapes {ids} do not match the parts {list(self.part_ids)}")
        self.n_parts = len(mesh.parts)

    def close(self) -> None:
        """Drop the Mitsuba objects and return cached JIT memory (call in long-lived workers).

        Most kernels Dr.Jit compiles for one scene are specific to it (sizes and
        offsets of that mesh) and stay resident in its in-memory kernel cache: a
        worker rendering model after model grew by about 0.07 MiB per model until
        the cache was flushed here. Kernels used again come back from Dr.Jit's disk
        cache (measured: no slower over 120 models). The collection scans only the objects
        made since the first scene of the process (:func:`freeze_long_lived`, where datagen runs the process).
        """
        import gc

        self.scene = self._params = None
        self._shapes = []
        gc.collect()
        if not self.variant.startswith("scalar"):
            import drjit as dr

            dr.flush_kernel_cache()
            dr.flush_malloc_cache()

    def __enter__(self) -> "MitsubaScene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _set_view(self, extrinsic: np.ndarray) -> None:
        p = self._params
        p["sensor.to_world"] = type(p["sensor.to_world"])(sensor_to_world(extrinsic))
        p["headlight.to_world"] = type(p["headlight.to_world"])(_light_to_world(extrinsic))
        p.update()

    def render_rgb(self, extrinsics: np.ndarray, spp: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Path-traced RGB views.

        Args:
            extrinsics: (V, 4, 4) (or (4, 4)) world-to-camera, OpenCV axes.
            spp: samples per pixel (box filter); one the scene's sampler renders without
                rounding (:func:`sampler_spp`).
            seed: base seed; view i uses a seed derived from (seed, i). The same
                seed gives identical images.

        Returns:
            rgb: (V, H, W, 3) uint8 sRGB over a black background;
            mask: (V, H, W) bool, alpha > 0.5.
        """
        import mitsuba as mi

        E = _check_extrinsics(extrinsics)
        self._check_open()
        spp = int(spp)
        if spp <= 0:
            raise ValueError(f"spp must be positive, got {spp}")
        check_sampler(self.sampler, spp)
        _ensure_variant(self.variant)
        H = W = self.resolution
        rgb = np.zeros((len(E), H, W, 3), dtype=np.uint8)
        mask = np.zeros((len(E), H, W), dtype=bool)
        for i, e in enumerate(E):
            self._set_view(e)
            view_seed = (int(seed) * 1_000_003 + i) & 0xFFFFFFFF
            img = np.array(mi.render(self.scene, spp=spp, seed=view_seed), dtype=np.float32)
            rgb[i] = linear_to_srgb_u8(img[..., :3])
            mask[i] = img[..., 3] > 0.5
        return rgb, mask

    def ray_cast(self, extrinsics: np.ndarray, with_part: bool = True, stride: int = 1
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Exact surface hits of one ray per pixel centre, ``scene.ray_intersect``.

        Ray directions follow the project camera: ``R^T K^-1 [u + 0.5, v + 0.5, 1]``
        from the camera centre. All views go through one vectorised call on the JIT
        variants.

        Args:
            extrinsics: (V, 4, 4) (or (4, 4)) world-to-camera, OpenCV axes.
            with_part: also return which part each ray hit (costs one comparison pass per part).
            stride: cast through every ``stride``-th row and column only (the pixels
                ``[::stride, ::stride]``); the maps are then (V, ceil(H/stride), ceil(W/stride)).

        Returns:
            depth: (V, H, W) float32 camera-space z of the first hit, 0 where empty;
            hit: (V, H, W) bool;
            position: (V, H, W, 3) float32 object-frame hit point, 0 where empty;
            part: (V, H, W) int16 index into ``mesh.parts`` of the part hit, -1 where empty
            (None when ``with_part`` is False).
        """
        E = _check_extrinsics(extrinsics)
        V = len(E)
        H = W = len(range(0, self.resolution, stride))
        v, y, x = np.mgrid[0:V, 0 : self.resolution : stride, 0 : self.resolution : stride]
        depth, hit, position, part = self.cast_pixels(E, v.ravel(), y.ravel(), x.ravel(), with_part)
        return (depth.reshape(V, H, W), hit.reshape(V, H, W), position.reshape(V, H, W, 3),
                part.reshape(V, H, W) if with_part else None)

    def cast_pixels(self, extrinsics: np.ndarray, views: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                    with_part: bool = False, K: np.ndarray | None = None, offsets: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Exact hits of the rays through the centres of the listed pixels ``(views[i], rows[i], cols[i])``
        (through the points ``offsets`` (N, 2) of each pixel instead, :func:`common.camera.pixel_rays_at`).

        ``K``: intrinsics of the views (default the scene's, ``camera.intrinsics(resolution)``);
        another one casts through the pixels of another camera (a cropped photograph's).

        Returns:
            depth (N,) float32 camera z (0 on a miss), hit (N,) bool, position (N, 3) float32
            object frame (0 on a miss), part (N,) int16 (-1 on a miss; None unless ``with_part``).
        """
        E = _check_extrinsics(extrinsics)
        self._check_open()
        _ensure_variant(self.variant)
        views = np.asarray(views, dtype=np.int64)
        origins, dirs = camera.pixel_rays_at(E, self.K if K is None else K, rows, cols, views, offsets)
        t, idx = self._intersect(origins, dirs, with_part)
        ok = np.isfinite(t)
        pts = origins + np.where(ok, t, 0.0)[:, None] * dirs  # the camera centre where the ray misses
        fwd = E[:, 2, :3][views]  # camera z of the hit: R[2] . (p - c)
        z = np.where(ok, ((pts - origins) * fwd).sum(1), 0.0)
        return (z.astype(np.float32), ok, np.where(ok[:, None], pts, 0).astype(np.float32),
                idx if with_part else None)

    def _check_open(self) -> None:
        if self.scene is None:
            raise RuntimeError("MitsubaScene was closed")

    def _intersect(self, origins: np.ndarray, dirs: np.ndarray, with_part: bool = True
                   ) -> tuple[np.ndarray, np.ndarray]:
        """(N,) float64 ray parameter t (inf on miss) and (N,) int16 part index (-1 on miss, or when
        ``with_part`` is False) of rays from ``origins`` (N, 3) along ``dirs`` (N, 3)."""
        import mitsuba as mi

        n = len(dirs)
        t = np.full(n, np.inf)
        idx = np.full(n, -1, dtype=np.int16)
        if self.variant.startswith("scalar"):
            by_id = {s.id(): k for s, k in self._shapes}
            for j, (o, d) in enumerate(zip(origins, dirs)):
                si = self.scene.ray_intersect(mi.Ray3f(mi.Point3f(*o), mi.Vector3f(d[0], d[1], d[2])))
                if si.is_valid():
                    t[j] = si.t
                    idx[j] = by_id[si.shape.id()]
            return t, idx
        o32 = origins.astype(np.float32)
        d32 = dirs.astype(np.float32)
        o = mi.Point3f(o32[:, 0], o32[:, 1], o32[:, 2])
        dv = mi.Vector3f(d32[:, 0], d32[:, 1], d32[:, 2])
        si = self.scene.ray_intersect(mi.Ray3f(o, dv))
        valid = np.array(si.is_valid(), dtype=bool)
        t[valid] = np.array(si.t, dtype=np.float64)[valid]
        if with_part:
            for shape, k in self._shapes:
                same = np.array(si.shape == mi.ShapePtr(shape), dtype=bool)
                idx[same & valid] = k
        return t, idx


def render_rgb_bare(
    mesh: Mesh, extrinsics: np.ndarray, resolution: int = 256, spp: int = 64, seed: int = 0,
    sampler: str = DEFAULT_SAMPLER,
) -> tuple[np.ndarray, np.ndarray]:
    """Build a :class:`MitsubaScene`, render it and close it: (V, H, W, 3) uint8 sRGB, (V, H, W) bool mask."""
    with MitsubaScene(mesh, resolution=resolution, sampler=sampler) as scene:
        return scene.render_rgb(extrinsics, spp=spp, seed=seed)
