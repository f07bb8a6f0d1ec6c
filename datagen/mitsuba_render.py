"""Mitsuba 3 rendering: variant selection, RGB input views and ray-cast reference maps.

Conventions are the project's (docs/DESIGN.md): OpenCV camera axes,
world-to-camera extrinsics ``x_cam = R @ x_obj + t``, intrinsics from
:func:`datagen.camera.intrinsics`, pixel centres at ``(u + 0.5, v + 0.5)`` and
depth as camera-space z. The mesh stays at the identity in the scene, so the
world frame is the object frame.

Mitsuba is imported lazily inside functions so that ``import datagen`` stays
light. The variant is chosen once per process by :func:`select_variant`:
``llvm_ad_rgb`` when a child-process probe proves that it renders (some libLLVM
builds abort the whole process on the first render, so it is never tried
in-process), else ``scalar_rgb``.

Colour handling: textures are uint8 sRGB images and are linearised by Mitsuba
(``raw=False``); vertex colours and material colours are display (sRGB) values
in [0, 1] and are linearised here, so a surface lit with unit radiance shows the
stored colour. Renders are composited over a black background and converted to
sRGB uint8.
"""

from __future__ import annotations

import glob
import json
import logging
import math
import os
import re
import subprocess
import sys
import textwrap
from importlib import metadata
from pathlib import Path

import numpy as np

from . import camera
from .meshdata import Mesh, MeshPart

logger = logging.getLogger(__name__)

#: Environment variable that forces a variant (e.g. ``scalar_rgb``).
VARIANT_ENV = "DATAGEN_MITSUBA_VARIANT"
#: Environment variable that moves the variant-decision cache (default ``~/.cache/datagen``).
CACHE_ENV = "DATAGEN_CACHE_DIR"
#: Variants this module supports (RGB reflectances and RGBA films).
SUPPORTED_VARIANTS = ("scalar_rgb", "llvm_ad_rgb", "cuda_ad_rgb")
#: Oldest libLLVM major version tried when searching the disk.
MIN_LLVM_MAJOR = 16
#: Seconds allowed for one child-process probe.
PROBE_TIMEOUT_S = 120.0

#: Radiance of the constant environment (linear, hidden from camera rays).
AMBIENT_RADIANCE = 0.2
#: Irradiance of the headlight (linear); a white surface facing it gets ``E cos / pi``.
HEADLIGHT_IRRADIANCE = 2.2
#: Direction the headlight travels, in OpenCV camera axes: from above-left, behind the camera.
HEADLIGHT_DIRECTION_CAM = (0.6, 0.8, 0.7)
#: Path length of the path tracer (direct light plus one bounce).
MAX_DEPTH = 3
#: Mitsuba samplers the RGB views may use (``bench/image_quality.py`` compares them).
SAMPLERS = ("independent", "stratified", "multijitter", "ldsampler")
#: The default sampler (with :data:`datagen.render.RenderConfig`'s spp; see DESIGN.md, "Input views").
DEFAULT_SAMPLER = "multijitter"


def sampler_spp(sampler: str, spp: int) -> int:
    """Samples per pixel Mitsuba 3 renders when ``sampler`` is asked for ``spp`` (its rounding).

    stratified: the next square; multijitter: ``b * ceil(spp / b)`` with ``b = floor(sqrt(spp))``;
    ldsampler: the next power of 4 (at least 4); independent: ``spp``. A test checks these
    against Mitsuba's own samplers.
    """
    spp = int(spp)
    if sampler == "stratified":
        return math.ceil(math.sqrt(spp)) ** 2
    if sampler == "multijitter":
        b = max(math.isqrt(spp), 1)
        return b * math.ceil(spp / b)
    if sampler == "ldsampler":
        p = 4
        while p < spp:
            p *= 4
        return p
    return spp


def check_sampler(sampler: str, spp: int | None = None) -> None:
    """ValueError unless ``sampler`` is one of :data:`SAMPLERS` and renders ``spp`` without rounding."""
    if sampler not in SAMPLERS:
        raise ValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
    if spp is not None and sampler_spp(sampler, spp) != int(spp):
        raise ValueError(f"spp {spp} with the {sampler} sampler would render {sampler_spp(sampler, spp)} "
                         "samples per pixel; ask for that number")


_STATE: dict | None = None
#: DRJIT_LIBLLVM_PATH as this process found it (part of the cache key; select_variant may change it).
_ORIGINAL_LIBLLVM = os.environ.get("DRJIT_LIBLLVM_PATH", "")
_PROBE_MARK = "DATAGEN_PROBE_OK"

_PROBE_CODE = textwrap.dedent(
    """
    import sys
    import numpy as np
    import mitsuba as mi
    mi.set_variant(sys.argv[1])
    tex = np.zeros((2, 2, 3), np.uint8); tex[0, 0] = 255
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "hide_emitters": True, "max_depth": 3},
        "sensor": {"type": "perspective", "fov": 40, "fov_axis": "x",
                   "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 8, "height": 8,
                            "pixel_format": "rgba", "rfilter": {"type": "box"}}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": 0.5}},
        "sun": {"type": "directional", "direction": [0, 0, -1],
                "irradiance": {"type": "rgb", "value": 1.0}},
        "ball": {"type": "sphere", "radius": 0.5,
                 "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse",
                          "reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(tex)}}}},
    })
    img = np.array(mi.render(scene, spp=2, seed=0))
    assert img.shape == (8, 8, 4) and np.isfinite(img).all() and img[..., 3].max() > 0.5, img
    if not sys.argv[1].startswith("scalar"):
        o = mi.Point3f(np.zeros(4), np.zeros(4), np.full(4, 4.0))
        d = mi.Vector3f(np.array([0.0, 0.0, 0.3, 0.0]), np.zeros(4), np.full(4, -1.0))
        si = scene.ray_intersect(mi.Ray3f(o, d))
        assert np.array(si.is_valid()).sum() >= 1
    print("%s", mi.__version__)
    """
    % _PROBE_MARK
)


# --------------------------------------------------------------------------- variant


def probe_variant(variant: str, libllvm_path: str | None = None, timeout: float = PROBE_TIMEOUT_S) -> bool:
    """Whether ``variant`` renders a tiny textured scene, tried in a child process.

    Args:
        variant: Mitsuba variant name.
        libllvm_path: value for ``DRJIT_LIBLLVM_PATH`` in the child (None keeps this
            process's environment).
        timeout: seconds before the child is killed and the probe counts as failed.

    Returns:
        True when the child exits cleanly and printed its success mark. A child that
        aborts (e.g. ``LLVM ERROR: Cannot select``) only fails the probe.
    """
    env = dict(os.environ)
    env.pop(VARIANT_ENV, None)
    if libllvm_path is not None:
        env["DRJIT_LIBLLVM_PATH"] = libllvm_path
    try:
        res = subprocess.run(
            [sys.executable, "-c", _PROBE_CODE, variant],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        logger.info("probe of %s (libLLVM %s) timed out after %.0f s", variant, libllvm_path, timeout)
        return False
    ok = res.returncode == 0 and _PROBE_MARK in res.stdout
    if not ok:
        lines = (res.stderr or "").strip().splitlines()
        errors = [ln for ln in lines if "ERROR" in ln or "Error" in ln]
        tail = errors[:1] or lines[-1:] or [""]
        logger.info(
            "probe of %s (libLLVM %s) failed: exit code %s, %s",
            variant,
            libllvm_path or env.get("DRJIT_LIBLLVM_PATH", "default"),
            res.returncode,
            tail[0][:200],
        )
    return ok


def libllvm_candidates(min_major: int = MIN_LLVM_MAJOR) -> list[str]:
    """libLLVM shared libraries found on disk with major version >= ``min_major``, newest first.

    Looks in the usual Debian/Ubuntu, Fedora, /usr/local and Homebrew places;
    paths that resolve to the same file are listed once.
    """
    patterns = [
        "/usr/lib/llvm-*/lib/libLLVM*.so*",
        "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
        "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
        "/usr/lib64/libLLVM*.so*",
        "/usr/lib64/llvm*/lib*/libLLVM*.so*",
        "/usr/local/lib/libLLVM*.so*",
        "/usr/local/opt/llvm*/lib/libLLVM*.dylib",
        "/opt/homebrew/opt/llvm*/lib/libLLVM*.dylib",
    ]
    found: dict[str, tuple[int, str]] = {}
    for pat in patterns:
        for path in glob.glob(pat):
            m = re.search(r"llvm-(\d+)/", path) or re.search(r"libLLVM[-.](?:so\.)?(\d+)", path)
            m = m or re.search(r"llvm@?(\d+)", path)
            if not m:
                continue
            major = int(m.group(1))
            if major < min_major or not os.path.isfile(path):
                continue
            real = os.path.realpath(path)
            # keep the shortest name per real file (libLLVM-19.so over libLLVM-19.so.1)
            if real not in found or len(path) < len(found[real][1]):
                found[real] = (major, path)
    ranked = sorted(found.values(), key=lambda mp: (-mp[0], len(mp[1]), mp[1]))
    return [p for _, p in ranked]


def _cache_file() -> Path | None:
    try:
        mi_version = metadata.version("mitsuba")
    except metadata.PackageNotFoundError:
        return None
    root = os.environ.get(CACHE_ENV) or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "datagen"
    )
    return Path(root) / f"mitsuba-variant-{mi_version}.json"


def _fingerprint() -> dict:
    return {
        "python": sys.executable,
        "drjit": _dist_version("drjit"),
        "mitsuba": _dist_version("mitsuba"),
        "env_libllvm": _ORIGINAL_LIBLLVM,
    }


def _dist_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return ""


def _read_cache() -> dict | None:
    path = _cache_file()
    if path is None or not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if data.get("fingerprint") != _fingerprint():
        return None
    lib = data.get("libllvm_path")
    if lib and not os.path.isfile(lib):
        return None
    if data.get("variant") not in SUPPORTED_VARIANTS:
        return None
    return data


def _write_cache(info: dict) -> None:
    path = _cache_file()
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({**info, "fingerprint": _fingerprint()}, indent=1))
        os.replace(tmp, path)
    except OSError as exc:  # a read-only home must not stop rendering
        logger.debug("could not write the variant cache %s: %s", path, exc)


def _find_llvm(variant: str = "llvm_ad_rgb") -> tuple[bool, str | None, str]:
    """Probe ``variant`` as is, then with each libLLVM candidate. (ok, libllvm path or None, reason)."""
    if probe_variant(variant):
        return True, os.environ.get("DRJIT_LIBLLVM_PATH") or None, "child-process probe succeeded"
    for lib in libllvm_candidates():
        if lib == os.environ.get("DRJIT_LIBLLVM_PATH"):
            continue
        if probe_variant(variant, libllvm_path=lib):
            return True, lib, f"child-process probe succeeded with DRJIT_LIBLLVM_PATH={lib}"
    return False, None, "child-process probe failed with the default libLLVM and every candidate on disk"


def _auto_decision(use_cache: bool) -> dict:
    if use_cache:
        cached = _read_cache()
        if cached is not None:
            cached = {k: cached[k] for k in ("variant", "reason", "libllvm_path")}
            cached["reason"] = f"{cached['reason']} (cached)"
            return cached
    ok, lib, reason = _find_llvm("llvm_ad_rgb")
    if ok:
        info = {"variant": "llvm_ad_rgb", "reason": reason, "libllvm_path": lib}
    else:
        info = {"variant": "scalar_rgb", "reason": f"fallback: llvm_ad_rgb {reason}", "libllvm_path": None}
    if use_cache:
        _write_cache(info)
    return info


def _activate(info: dict) -> None:
    """Point DRJIT_LIBLLVM_PATH at the chosen library, then set the variant."""
    lib = info.get("libllvm_path")
    if lib and os.environ.get("DRJIT_LIBLLVM_PATH") != lib:
        if "drjit" in sys.modules:
            logger.warning("drjit was imported before DRJIT_LIBLLVM_PATH was set to %s; it may not take effect", lib)
        os.environ["DRJIT_LIBLLVM_PATH"] = lib
    import mitsuba as mi

    if info["variant"] not in mi.variants():
        raise RuntimeError(f"Mitsuba {mi.__version__} was built without variant {info['variant']!r}")
    if mi.variant() != info["variant"]:
        mi.set_variant(info["variant"])


def select_variant(prefer: str | None = None, *, use_cache: bool = True) -> str:
    """Choose, set and return the Mitsuba variant of this process.

    Order: the ``DATAGEN_MITSUBA_VARIANT`` environment variable, then ``prefer``,
    then the automatic choice: ``llvm_ad_rgb`` if a child-process probe renders
    with it (first with the default libLLVM, then with each library from
    :func:`libllvm_candidates`, setting ``DRJIT_LIBLLVM_PATH`` for this process to
    the one that works), else ``scalar_rgb``. The automatic decision is kept for
    the process and in a JSON file under ``$DATAGEN_CACHE_DIR`` (default
    ``~/.cache/datagen``) keyed by the Mitsuba version and the environment, so
    that workers skip the probe. A forced LLVM variant is probed too (to find a
    working libLLVM) and raises ``RuntimeError`` if none works, rather than
    letting the first render abort the process.

    Args:
        prefer: a variant from :data:`SUPPORTED_VARIANTS`, or None.
        use_cache: read and write the on-disk decision cache.

    Returns:
        the variant name, also set with ``mi.set_variant``.
    """
    global _STATE
    forced = os.environ.get(VARIANT_ENV) or None
    wanted = forced or prefer
    source = f"environment variable {VARIANT_ENV}" if forced else "requested by the caller"
    if wanted is not None and wanted not in SUPPORTED_VARIANTS:
        name = VARIANT_ENV if forced else "prefer"
        raise ValueError(f"{name}={wanted!r} is not a supported variant; choose one of {SUPPORTED_VARIANTS}")

    before = _STATE
    if wanted is None:
        if _STATE is None or not _STATE.get("auto"):
            info = _auto_decision(use_cache)
            info["auto"] = True
            _STATE = info
    elif _STATE is None or _STATE["variant"] != wanted:
        info = {"variant": wanted, "reason": source, "libllvm_path": None, "auto": False}
        if wanted.startswith("llvm"):
            cached = _read_cache() if use_cache else None
            if cached is not None and cached["variant"] == wanted:
                info["libllvm_path"] = cached["libllvm_path"]
            else:
                ok, lib, why = _find_llvm(wanted)
                if not ok:
                    raise RuntimeError(f"variant {wanted!r} ({source}) cannot render here: {why}")
                info["libllvm_path"] = lib
        _STATE = info
    _activate(_STATE)
    if _STATE is before:
        return _STATE["variant"]
    logger.info(
        "Mitsuba variant %s (%s%s)",
        _STATE["variant"],
        _STATE["reason"],
        f", libLLVM {_STATE['libllvm_path']}" if _STATE.get("libllvm_path") else "",
    )
    return _STATE["variant"]


def variant_info() -> dict:
    """Plain dict for the manifest: ``variant``, ``reason``, ``libllvm_path``, ``mitsuba_version``.

    Selects the variant first if nothing has been selected yet.
    """
    if _STATE is None:
        select_variant()
    assert _STATE is not None
    return {
        "variant": _STATE["variant"],
        "reason": _STATE["reason"],
        "libllvm_path": _STATE.get("libllvm_path"),
        "mitsuba_version": _dist_version("mitsuba"),
    }


def _ensure_variant(variant: str) -> None:
    import mitsuba as mi

    if mi.variant() != variant:
        mi.set_variant(variant)


# --------------------------------------------------------------------------- colour


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """sRGB display values in [0, 1] to linear (float64, same shape)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb_u8(x: np.ndarray) -> np.ndarray:
    """Linear RGB (any shape) to sRGB uint8 (values clipped to [0, 1], rounded)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


# --------------------------------------------------------------------------- meshes


def _part_arrays(part: MeshPart, where: str):
    v = np.asarray(part.vertices, dtype=np.float64)
    f = np.asarray(part.faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"{where}: vertices must be (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"{where}: faces must be (m, 3), got {f.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{where}: vertices contain NaN or inf")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"{where}: face indices must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]")
    return v, f


def _part_reflectance(part: MeshPart, where: str) -> tuple[dict, str]:
    """Mitsuba reflectance dict of a part and its kind: 'texture', 'vertex_color' or 'color'."""
    import mitsuba as mi

    if part.texture is not None:
        if part.uv is None:
            raise ValueError(f"{where}: has a texture but no uv coordinates")
        img = np.asarray(part.texture)
        if img.dtype != np.uint8:
            raise ValueError(f"{where}: texture must be uint8, got {img.dtype}")
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] not in (3, 4) or min(img.shape[:2]) < 1:
            raise ValueError(f"{where}: texture must be (h, w, 3) uint8, got {img.shape}")
        img = np.array(img[..., :3], dtype=np.uint8, order="C", copy=True)  # writable, C order
        # uint8 bitmaps are sRGB-encoded; raw=False linearises them for the sRGB output
        return {"type": "bitmap", "bitmap": mi.Bitmap(img), "raw": False, "filter_type": "bilinear"}, "texture"
    if part.vertex_colors is not None:
        return {"type": "mesh_attribute", "name": "vertex_color"}, "vertex_color"
    col = np.asarray(part.color, dtype=np.float64).reshape(-1)
    if col.shape != (3,):
        raise ValueError(f"{where}: color must be (3,), got {col.shape}")
    return {"type": "rgb", "value": srgb_to_linear(col).tolist()}, "color"


def make_mitsuba_mesh(part: MeshPart, name: str):
    """One ``mi.Mesh`` (two-sided diffuse) from a :class:`MeshPart`; the only place that knows the mesh API.

    Positions are the object frame, at the identity transform. Texture
    coordinates are flipped (``v -> 1 - v``) because Mitsuba samples image row
    0 at v = 0. Vertex colours are added as the ``vertex_color`` attribute
    (linearised from display values) and read by a ``mesh_attribute`` texture.

    Raises:
        ValueError: malformed arrays, naming ``name`` and the problem.
        RuntimeError: a Mitsuba version whose mesh API this adapter does not know.
    """
    import mitsuba as mi

    if tuple(int(x) for x in mi.__version__.split(".")[:2]) >= (3, 10):
        raise RuntimeError(
            f"Mitsuba {mi.__version__}: the mesh constructor changed in 3.10; this adapter supports 3.9 "
            "(the project pins mitsuba<3.10)"
        )
    where = f"mesh part {name!r} ({part.name})"
    v, f = _part_arrays(part, where)
    refl, kind = _part_reflectance(part, where)
    bsdf = mi.load_dict({"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": refl}})
    props = mi.Properties()
    props["bsdf"] = bsdf
    has_uv = kind == "texture"
    mesh = mi.Mesh(part.name or name, len(v), len(f), props, False, has_uv)
    params = mi.traverse(mesh)
    params["vertex_positions"] = v.astype(np.float32).ravel()
    params["faces"] = f.astype(np.uint32).ravel()
    if has_uv:
        uv = np.asarray(part.uv, dtype=np.float64)
        if uv.shape != (len(v), 2):
            raise ValueError(f"{where}: uv must be ({len(v)}, 2), got {uv.shape}")
        uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
        params["vertex_texcoords"] = uv.astype(np.float32).ravel()
    params.update()
    if kind == "vertex_color":
        vc = np.asarray(part.vertex_colors, dtype=np.float64)
        if vc.shape != (len(v), 3):
            raise ValueError(f"{where}: vertex_colors must be ({len(v)}, 3), got {vc.shape}")
        mesh.add_attribute("vertex_color", 3, srgb_to_linear(vc).astype(np.float32).ravel())
    return mesh


# --------------------------------------------------------------------------- cameras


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
    E = np.asarray(extrinsic, dtype=np.float64)
    cam_to_world = np.eye(4)
    R, t = E[:3, :3], E[:3, 3]
    cam_to_world[:3, :3] = R.T
    cam_to_world[:3, 3] = -R.T @ t
    return cam_to_world @ np.diag([-1.0, -1.0, 1.0, 1.0])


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


def pixel_rays(extrinsic: np.ndarray, K: np.ndarray, height: int, width: int, stride: int = 1
               ) -> tuple[np.ndarray, np.ndarray]:
    """Rays through the pixel centres of one view (every ``stride``-th row and column).

    Returns:
        origin: (3,) float64 camera centre, object frame;
        directions: (H * W, 3) float64 unit directions ``R^T K^-1 [u+0.5, v+0.5, 1]``
        (normalised), row-major over (v, u).
    """
    v, u = np.mgrid[0:height:stride, 0:width:stride]
    return pixel_rays_at(extrinsic, K, v.ravel(), u.ravel())


def pixel_rays_at(extrinsic: np.ndarray, K: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                  views: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rays through the centres of the pixels ``(rows[i], cols[i])``.

    ``extrinsic`` is one view's (4, 4), or (N, 4, 4), one per pixel; or, with ``views``
    (N,) indices, (V, 4, 4) and pixel i is in view ``views[i]`` (the same rays as
    ``extrinsic[views]``, without building the (N, 4, 4) stack).

    Returns:
        origin: (3,) float64 camera centre, object frame (or (N, 3) for per-pixel extrinsics);
        directions: (N, 3) float64 unit vectors.
    """
    E = np.asarray(extrinsic, dtype=np.float64)
    R, t = E[..., :3, :3], E[..., :3, 3]
    K = np.asarray(K, dtype=np.float64)
    y = ((np.asarray(rows) + 0.5) - K[1, 2]) / K[1, 1]
    x = ((np.asarray(cols) + 0.5) - K[0, 2] - K[0, 1] * y) / K[0, 0]
    if views is None:
        def r(a, b):
            return R[..., a, b]
    else:
        views = np.asarray(views, dtype=np.int64)

        def r(a, b):
            return R[:, a, b][views]
    # R^T [x, y, 1] = x R[0] + y R[1] + R[2], written out (much faster than an (N, 3) matmul)
    d = np.empty((len(x), 3))
    for j in range(3):
        d[:, j] = x * r(0, j) + y * r(1, j) + r(2, j)
    d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
    origin = -np.einsum("...ji,...j->...i", R, t)  # -R^T t
    return (origin if views is None else origin[views]), d


# --------------------------------------------------------------------------- scene


class MitsubaScene:
    """A Mitsuba scene of one mesh, reused for every view.

    The scene holds one ``mi.Mesh`` per non-empty :class:`MeshPart` (two-sided
    diffuse), a constant environment (hidden from camera rays, so the alpha
    channel is the silhouette), a headlight (directional, fixed relative to the
    camera) and one perspective sensor whose ``to_world`` is updated per view.

    Args:
        mesh: the model, object frame.
        resolution: image width = height in pixels; intrinsics are
            ``datagen.camera.intrinsics(resolution)``.
        variant: Mitsuba variant; None selects it with :func:`select_variant`.
        sampler: Mitsuba sampler of the RGB views, one of :data:`SAMPLERS` (``bench/image_quality.py``
            measures them).
    """

    def __init__(self, mesh: Mesh, resolution: int = 256, *, variant: str | None = None,
                 sampler: str = DEFAULT_SAMPLER):
        if not isinstance(mesh, Mesh):
            raise TypeError(f"mesh must be a datagen.meshdata.Mesh, got {type(mesh).__name__}")
        resolution = int(resolution)
        if resolution <= 0:
            raise ValueError(f"resolution must be positive, got {resolution}")
        check_sampler(sampler)
        self.sampler = sampler
        self.variant = select_variant(variant) if variant is not None or _STATE is None else _STATE["variant"]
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
        cache (measured: no slower over 120 models).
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
                    with_part: bool = False, K: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Exact hits of the rays through the centres of the listed pixels ``(views[i], rows[i], cols[i])``.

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
        origins, dirs = pixel_rays_at(E, self.K if K is None else K, rows, cols, views)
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
