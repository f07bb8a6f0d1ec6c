"""The Mitsuba variant of this process, chosen once by :func:`select_variant`.

``llvm_ad_rgb`` when a child-process probe proves that it renders (some libLLVM builds abort
the whole process on the first render, so it is never tried in-process), else ``scalar_rgb``;
the decision is cached on disk per Mitsuba version and environment.
"""

from __future__ import annotations

import glob
import json
import logging
import os
import re
import subprocess
import sys
import textwrap
from importlib import metadata
from pathlib import Path

logger = logging.getLogger(__package__)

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
