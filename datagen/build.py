"""Dataset builds: plan, render in parallel (joblib loky or Dask), resume, record failures.

The plan is a pure function of the catalogue entry and the source listing: the
models sorted by key, cut into shards of ``shard_size``. Every model's seed
comes from the build seed and its key (:func:`datagen.render.model_seed`), so
the arrays do not depend on ``--jobs``, the backend or the order of work.

Workers get plain data (the models of one shard and the settings), render, and
write their shard under a unique temporary name that is published once
complete, and only if no file has its name yet (a Dask task that runs twice
finds its twin's identical file and keeps it); they never write the manifest.
The parent collects results under a progress bar and rewrites ``manifest.yaml``
after every shard.

A build holds an exclusive lock on its output folder (:func:`common.files.folder_lock`):
a second build into the same folder is refused with one line naming the
holder. Rerunning a build removes the leftovers of killed runs
(:func:`datagen.shards.remove_leftovers`) and keeps a finished shard only when
its sha256 equals the one the previous manifest recorded and its stored keys
equal the plan (``plan_hash``, ``planned_keys`` and the ``key`` dataset); any
other shard is rebuilt and the log says why. So an interrupted build ends with
exactly the dataset an uninterrupted one gives.
"""

from __future__ import annotations

import gc
import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common import camera, limits
from . import shards
from common.errors import InputError, expected
from common.files import LOCK_NAME, TMP_PREFIX, folder_lock
from common.options import check_values, declared_option, marked
from .render import add_check_columns, model_seed, render_model
from .settings import RESUME, BuildOptions, RenderConfig, read_render_block
from .sources.pix3d_photos import photo_shapes, source_settings
from common.version import package_version

log = logging.getLogger(__name__)

PACKAGE_VERSION = package_version()


@expected
class BuildError(RuntimeError):
    """A build cannot start or go on (bad catalogue entry, foreign output folder, ...)."""


#: Environment variable: threads of each build worker's Dr.Jit and numba pools (default: the
#: cores over ``--jobs`` for local workers, each pool's own default for a Dask scheduler's).
THREADS_ENV = "DENSEPC_WORKER_THREADS"


@dataclass
class ShardTask:
    """One unit of work: the models of one shard (plain data, picklable)."""

    index: int
    refs: list  # list of datagen.sources.ModelRef
    render: dict
    build_seed: int
    plan_hash: str
    out: str
    variant: str
    env: dict
    strict_materials: bool = False
    photo: dict | None = None  # Pix3D photo settings (datagen.sources.pix3d_photos.source_settings), None otherwise
    threads: int | None = None  # Dr.Jit and numba threads of the worker (worker_threads); None: their default


def printable(text: str) -> str:
    """``text`` as valid UTF-8: undecodable bytes of file names (surrogate escapes) become ``\\xNN``."""
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def mesh_for_ref(ref, strict_materials: bool = False):
    """The normalised Mesh of a ModelRef (procedural, or a file through datagen.mesh).

    ``strict_materials``: refuse (MeshError) a model whose MTL or texture is missing
    instead of loading it degraded (``Mesh.degraded``)."""
    from . import mesh as meshlib

    extra = dict(ref.extra) if ref.extra else {}
    if ref.path is None:
        from .procedural import make_shape

        m = make_shape(extra.get("category", ref.category), int(extra["index"]), int(extra.get("seed", 0)))
        return meshlib.normalise(meshlib.validate_mesh(m))
    return meshlib.prepare_mesh(ref.path, root=ref.root, strict_materials=strict_materials)


def add_mesh_columns(row: dict, mesh) -> dict:
    """The shard's per-model ``degraded`` dataset: the mesh's reasons joined by ``"; "``, empty when complete."""
    row["degraded"] = "; ".join(getattr(mesh, "degraded", ()))
    return row


def parse_model_spec(spec: str, root=None):
    """A ModelRef from a command-line spec: a mesh path (root, key and category by
    :func:`datagen.sources.model_ref_for_file`, so ShapeNetCore layouts are recognised;
    ``root`` for other layouts), or ``procedural/<category>/<index>[/<seed>]``."""
    from .sources import ModelRef, make_extra, model_ref_for_file

    p = Path(spec)
    if spec.startswith("procedural/") and not p.exists():
        parts = spec.split("/")
        if len(parts) not in (3, 4):
            raise ValueError(f"procedural spec must be procedural/<category>/<index>[/<seed>], got {spec!r}")
        cat, idx = parts[1], int(parts[2])
        seed = int(parts[3]) if len(parts) == 4 else 0
        return ModelRef(key=f"procedural/{cat}/{idx}", category=cat, split="test", path=None, root=None,
                        synset=None, extra=make_extra(category=cat, index=idx, seed=seed))
    return model_ref_for_file(p, root)


def _resumed(**values) -> dict:
    """The build options a resumed build must share (:data:`datagen.settings.RESUME`): name -> value."""
    assert set(values) == set(marked(BuildOptions, RESUME)), values
    return values


def _plan_hash(render: dict, build_seed: int, keys: list[str], strict_materials: bool = False,
               photo: dict | None = None) -> str:
    gt = render.get("gt")
    if isinstance(gt, dict) and gt.get("fixed_edges") == "centre":
        # the rule of every build before the setting existed: those shards keep their hash
        render = {**render, "gt": {k: v for k, v in gt.items() if k not in ("fixed_edges", "coverage_rays")}}
    plan = {"render": render, "seed": build_seed, "keys": keys, "schema": shards.SCHEMA_VERSION}
    for name, value in _resumed(strict_materials=strict_materials).items():
        if value != declared_option(BuildOptions, name)[0].default:
            plan[name] = value  # (only when not the default, so that the shards of earlier builds keep their hash)
    # the effective sampler: a render block without one meant another sampler in earlier versions
    plan["sampler"] = render.get("sampler", RenderConfig.sampler)
    if photo is not None:
        plan["photo"] = photo
    blob = json.dumps(plan, sort_keys=True)
    return hashlib.sha256(blob.encode("utf-8", "surrogateescape")).hexdigest()[:16]


def empty_shapes(cfg: RenderConfig) -> dict:
    r, v = cfg.resolution, cfg.views
    return {
        "rgb": ((v, r, r, 3), np.uint8), "mask": ((v, r, r), bool), "in_extrinsic": ((v, 4, 4), np.float32),
        "coord": ((v, r, r, 3), np.float16), "coord_mask": ((v, r, r), bool),
        "view_depth": ((8, r, r), np.float32), "view_texture": ((8, r, r, 3), np.uint8),
        "points": ((cfg.points, 6), np.float32),
        "gt_off_fraction": ((), np.float32), "coord_off_fraction": ((), np.float32),
        "silhouette_iou": ((), np.float32), "degraded": ((), str),
    }


def shard_attrs(cfg: RenderConfig, variant: str) -> dict:
    return {
        "K": camera.intrinsics(cfg.resolution),
        "view_extrinsic": camera.fixed_views(),
        "resolution": int(cfg.resolution),
        "mitsuba_variant": variant,
    }


_LIBC = None


def trim_heap() -> None:
    """Hand freed heap pages back to the OS (glibc ``malloc_trim``; a no-op elsewhere).

    A worker renders model after model, each allocating and freeing arrays of tens
    of MB; glibc raises its mmap threshold after such frees and then serves them
    from the heap, where freed pages stay resident. Trimming after every model
    keeps a long-running worker's RSS at its working-set size.
    """
    global _LIBC
    if _LIBC is None:
        try:
            import ctypes

            lib = ctypes.CDLL("libc.so.6")
            lib.malloc_trim.argtypes = [ctypes.c_size_t]
            _LIBC = lib
        except (OSError, AttributeError):
            _LIBC = False
    if _LIBC:
        _LIBC.malloc_trim(0)


def render_rows(refs, cfg: RenderConfig, build_seed: int, on_model=None, strict_materials: bool = False,
                photo: dict | None = None):
    """Render a list of ModelRefs; returns (rows, kept refs, failures [(key, reason)], stats list).

    Each row carries ``degraded`` (:func:`add_mesh_columns`); with ``strict_materials`` a model
    with a missing MTL or texture is a failure instead. A Pix3D ref (one with an ``image``)
    has its photograph as input view (:func:`datagen.sources.pix3d_photos.photo_row`, with ``photo``'s settings)."""
    from .mesh import MeshError

    rows, kept, failures, stats = [], [], [], []
    for ref in refs:
        try:
            if ref.get("image") is not None:
                from .sources.pix3d_photos import photo_row

                row, st, mesh = photo_row(ref, cfg, model_seed(build_seed, ref.key), strict_materials,
                                          **(photo or {}))
            else:
                mesh = mesh_for_ref(ref, strict_materials)
                row, st = render_model(mesh, cfg, model_seed(build_seed, ref.key))
        except MeshError as e:
            failures.append((printable(ref.key), printable(str(e.problem))))
        except InputError as e:
            failures.append((printable(ref.key), printable(" ".join(str(e).split()))))
        except MemoryError:
            failures.append((printable(ref.key), "out of memory while rendering"))
        except Exception as e:  # a model never crashes the build
            msg = str(e).splitlines()[0] if str(e) else ""
            failures.append((printable(ref.key), printable(f"{type(e).__name__}: {msg}")))
        else:
            rows.append(add_mesh_columns(add_check_columns(row, st), mesh))
            kept.append(ref)
            stats.append(st)
        if on_model is not None:
            on_model(ref)
        gc.collect()
        trim_heap()
    return rows, kept, failures, stats


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def worker_threads(jobs: int, scheduler: str | None) -> int | None:
    """Threads per build worker: :data:`THREADS_ENV` when set, else the cores over ``jobs``
    for local workers and None (each pool's own default) for the workers of a scheduler."""
    text = os.environ.get(THREADS_ENV)
    if text:
        try:
            n = int(text)
        except ValueError:
            n = 0
        if n < 1:
            raise BuildError(f"{THREADS_ENV}={text!r}: expected a positive integer")
        return n
    return None if scheduler else max(1, available_cores() // max(int(jobs), 1))


def set_worker_threads(n: int) -> None:
    """Size Dr.Jit's and numba's thread pools of this process to ``n`` threads.

    Each pool starts with one thread per core, so several workers on one machine would
    run several times as many threads as there are cores (``bench/build.py`` measures it).
    """
    import drjit as dr

    dr.set_thread_count(n)
    try:
        import numba

        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    except ImportError:  # pragma: no cover - numba is a dependency
        pass


def run_shard(task: ShardTask) -> dict:
    """Worker entry point: render one shard's models and write the shard atomically."""
    for k, v in task.env.items():
        os.environ.setdefault(k, v)
    from .mitsuba import select_variant
    from .mitsuba.scene import freeze_long_lived

    select_variant(task.variant)
    freeze_long_lived()
    if task.threads and not task.variant.startswith("scalar"):
        set_worker_threads(task.threads)
    cfg = RenderConfig.from_dict(task.render)
    t0 = time.perf_counter()
    rows, kept, failures, stats = render_rows(task.refs, cfg, task.build_seed, strict_materials=task.strict_materials,
                                              photo=task.photo)
    degraded = [(printable(r.key), printable(row["degraded"])) for r, row in zip(kept, rows) if row["degraded"]]
    attrs = shard_attrs(cfg, task.variant)
    attrs["plan_hash"] = task.plan_hash
    attrs["planned_keys"] = json.dumps([printable(r.key) for r in task.refs])
    attrs["failures"] = json.dumps(failures)
    attrs["degraded"] = json.dumps(degraded)
    agreement = _summarise(stats)
    # kept with the shard, so that a resumed build's manifest still sums every shard's figures
    attrs["raycast_agreement"] = json.dumps(agreement, sort_keys=True)
    with shards.ShardWriter(task.out, len(task.refs), attrs, first_index=task.index, replace=False,
                            empty_shapes={**empty_shapes(cfg), **(photo_shapes() if task.photo is not None else {})}) as w:
        for r, row in zip(kept, rows):
            w.add(printable(r.key), printable(r.category), r.split, **row)
    info = w.entries[0]
    info.update(index=task.index, failures=failures, degraded=degraded, seconds=time.perf_counter() - t0,
                agreement=agreement, models=len(task.refs))
    return info


def _summarise(stats: list[dict]) -> dict:
    def vals(path):
        out = []
        for s in stats:
            d = s
            for p in path:
                d = d.get(p, {}) if isinstance(d, dict) else {}
            if isinstance(d, (int, float)) and np.isfinite(d):
                out.append(float(d))
        return out

    summary = {}
    for name, path in [("view_depth_off_fraction", ("view_depth_vs_raycast", "off_fraction")),
                       ("coord_depth_off_fraction", ("coord_depth_vs_raycast", "off_fraction")),
                       ("silhouette_iou", ("silhouette_iou",)),
                       ("coord_mean_error", ("coord_vs_raycast", "mean_error")),
                       ("coord_pixel_footprint", ("coord_vs_raycast", "mean_pixel_footprint")),
                       ("edge_pixels", ("edge_rays", "edge_pixels")),
                       ("edge_pixels_unmatched", ("edge_rays", "unmatched"))]:
        v = vals(path)
        if v:
            summary[name] = {"mean": float(np.mean(v)), "max": float(np.max(v)), "min": float(np.min(v)), "n": len(v)}
    return summary


def _existing_shard(path: Path, plan_hash: str, keys: list[str], recorded: dict | None) -> dict | None:
    """Info of a finished shard that may be kept on resume, else None (the shard is removed and
    the log says why). Kept only when its sha256 equals ``recorded`` (the previous manifest's
    entry) and its stored keys equal the plan."""
    if not path.exists():
        return None
    why = None
    if recorded is None or not recorded.get("sha256"):
        why = "it is not recorded in the previous manifest"
    else:
        digest = shards.sha256_file(path)
        if digest != recorded["sha256"]:
            why = f"its sha256 {digest[:12]}... differs from the manifest's {str(recorded['sha256'])[:12]}..."
    if why is None:
        try:
            with shards.open_shard(path) as f:
                planned = json.loads(f.attrs.get("planned_keys", "null"))
                stored = shards.decode_strings(f["key"][()]) if "key" in f else None
                failures = json.loads(f.attrs.get("failures", "[]"))
                degraded = json.loads(f.attrs.get("degraded", "[]"))  # (absent from older shards)
                agreement = json.loads(f.attrs.get("raycast_agreement", "{}"))  # (absent from older shards)
                rows = int(f.attrs.get("rows", -1))
                if f.attrs.get("plan_hash") != plan_hash:
                    why = "it was built with other settings (plan_hash)"
                elif planned != [printable(k) for k in keys]:
                    why = "its planned keys differ from the plan"
                elif stored is None or stored != [k for k in planned if k not in {x[0] for x in failures}]:
                    why = "its stored keys differ from the plan"
        except (shards.ShardError, ValueError, TypeError, KeyError, OSError) as e:
            why = f"it is unreadable ({' '.join(str(e).split())})"
    if why is not None:
        log.warning("%s: rebuilding it: %s", path.name, why)
        path.unlink()
        return None
    return {"file": path.name, "rows": rows, "sha256": recorded["sha256"], "bytes": path.stat().st_size,
            "failures": [tuple(x) for x in failures], "degraded": [tuple(x) for x in degraded], "resumed": True,
            "agreement": agreement}


def plan(entry: dict, source_root=None, limit: int | None = None, name: str = "", skipped: list | None = None):
    """(render config dict, build seed, shard size, refs sorted by key) of a catalogue entry.

    ``skipped``: receives ``(record, reason)`` of the source records the listing refused."""
    from .sources import resolve_source, validate_entry

    validate_entry(name or entry.get("name", "<entry>"), entry)  # (the render block with every other field)
    cfg, keys = read_render_block(entry["render"])
    shard_size, build_seed = int(keys["shard_size"]), int(keys["seed"])
    if limit is not None:
        entry = {**entry, "limit": int(limit)}
    refs = resolve_source(entry, source_root, skipped=skipped)
    refs = sorted(refs, key=lambda r: r.key)
    return cfg.to_dict(), build_seed, shard_size, refs


def make_manifest(name, entry, cfg_dict, build_seed, shard_size, refs, done: dict, n_shards, variant_info,
                  source_root, complete: bool, strict_materials: bool = False, skipped=(),
                  photo: dict | None = None) -> dict:
    failures = []
    degraded = []
    agreement = {}
    for i in sorted(done):
        failures += [{"key": k, "reason": r} for k, r in done[i].get("failures", [])]
        degraded += [{"key": k, "reason": r} for k, r in done[i].get("degraded", [])]
        for k, v in (done[i].get("agreement") or {}).items():
            agreement.setdefault(k, []).append(v)
    failed = {f["key"] for f in failures}
    counts: dict = {}
    for r in refs:
        if printable(r.key) in failed:
            continue
        c = counts.setdefault(r.category, {})
        c[r.split] = c.get(r.split, 0) + 1
    agg = {}
    for k, lst in agreement.items():
        n = sum(x["n"] for x in lst)
        agg[k] = {"mean": float(sum(x["mean"] * x["n"] for x in lst) / n), "max": max(x["max"] for x in lst),
                  "min": min(x["min"] for x in lst), "n": n}
    K = camera.intrinsics(cfg_dict["resolution"])
    return {
        "schema_version": shards.SCHEMA_VERSION,
        "package_version": PACKAGE_VERSION,
        "name": name,
        "description": entry.get("description", ""),
        "complete": bool(complete),
        "config": {"render": cfg_dict, "seed": build_seed, "shard_size": shard_size,
                   "strict_materials": bool(strict_materials), **({"photo": photo} if photo is not None else {})},
        "conventions": {
            "frame": "object frame, bounding box centred, unit diagonal",
            "camera": "pinhole, OpenCV axes (x right, y down, z forward), world-to-camera [R|t]",
            "K": K.tolist(),
            "pixel": "pixel (u, v) covers [u, u+1) x [v, v+1); back-projection through (u+0.5, v+0.5)",
            "depth": "camera-space z, float32, 0 = empty",
            "fixed_views": camera.fixed_view_positions().tolist(),
            "input_views": {"distribution": "uniform in area on the sphere band", "distance": camera.CAMERA_DISTANCE,
                            "elevation_range": cfg_dict["elevation_range"], "seed": "per model from build seed and key"},
        },
        "source": {**dict(entry.get("source", {})), **({"root": str(source_root)} if source_root else {})},
        "categories": entry.get("categories", {}),
        "counts": counts,
        "mitsuba": variant_info,
        # the HDF5 filters of the shards' array datasets (older builds: LZF, not recorded)
        "compression": dict(shards.COMPRESSION),
        "shards_planned": int(n_shards),
        "shards": [{k: done[i][k] for k in ("file", "rows", "sha256", "bytes")} for i in sorted(done)],
        "failures": failures,
        # models rendered with the default material (missing MTL or texture), with the reason
        "degraded": degraded,
        "raycast_agreement": agg,
        # source records the listing refused (Pix3D: bad fields, files or poses), one line each
        "skipped": [{"record": printable(str(w)), "reason": printable(str(r))} for w, r in skipped],
    }


def build(name: str, out, *, source_root=None, jobs: int = BuildOptions.jobs, backend: str = BuildOptions.backend,
          scheduler: str | None = None, limit: int | None = None, catalogue=None, entry: dict | None = None,
          progress: bool = True, recycle: int = BuildOptions.recycle, strict_materials: bool | None = None) -> dict:
    """Build (or resume) catalogue dataset ``name`` into folder ``out``; returns the manifest.

    The options are those of ``python -m datagen build`` (:class:`datagen.settings.BuildOptions`).

    ``recycle``: worker processes are replaced after rendering this many shards each, so that
    memory stays flat over long builds: loky workers (several jobs), a local Dask cluster, and
    the workers of an external ``scheduler`` (restarted through their nannies; workers started
    without a nanny are left running, with a warning).
    ``strict_materials``: models with a missing MTL or texture fail instead of being rendered
    degraded; None takes the entry's ``strict_materials`` (default false).
    """
    from .sources import catalogue_entry

    check_build_args(out, jobs=jobs, limit=limit, recycle=recycle, backend=backend)
    if entry is None:
        entry = catalogue_entry(name, catalogue)
    out = Path(out)
    if strict_materials is None:
        strict_materials = bool(entry.get("strict_materials", False))
    skipped: list = []
    cfg_dict, build_seed, shard_size, refs = plan(entry, source_root, limit, name, skipped)
    try:
        photo = source_settings(entry.get("source") or {})
    except ValueError as e:
        raise BuildError(f"dataset {name!r}: {e}") from None
    if not refs:
        raise BuildError(f"dataset {name!r}: the source lists no models"
                         + (f" ({len(skipped)} records skipped; first: {skipped[0][0]}: {skipped[0][1]})"
                            if skipped else ""))
    with folder_lock(out, f"build {name}"):
        return _build_locked(name, out, entry, cfg_dict, build_seed, shard_size, refs, source_root, jobs, backend,
                             scheduler, progress, recycle, strict_materials, skipped, photo)


def check_build_args(out, *, jobs: int = BuildOptions.jobs, limit: int | None = None,
                     recycle: int = BuildOptions.recycle, backend: str = BuildOptions.backend) -> None:
    """Refuse bad build arguments before any work (InputError naming the option; the values
    by their declaration in :class:`datagen.settings.BuildOptions`)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "--out names a file, not a folder")
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise InputError(out, "output folder is not writable")
    check_values(BuildOptions, jobs=jobs, limit=limit, recycle=recycle, backend=backend)


def _foreign_entries(out: Path) -> list[str]:
    """Names in ``out`` that no build writes (a folder without a manifest must hold only these)."""
    ours = (shards.MANIFEST, LOCK_NAME)
    return sorted(p.name for p in out.iterdir()
                  if p.name not in ours and not p.name.startswith(TMP_PREFIX) and not p.name.startswith("shard-"))


def _build_locked(name, out: Path, entry, cfg_dict, build_seed, shard_size, refs, source_root, jobs, backend,
                  scheduler, progress, recycle, strict_materials, skipped=(), photo=None) -> dict:
    from .mitsuba import select_variant, variant_info

    chunks = [refs[i:i + shard_size] for i in range(0, len(refs), shard_size)]
    hashes = [_plan_hash(cfg_dict, build_seed, [r.key for r in c], strict_materials, photo) for c in chunks]

    mpath = out / shards.MANIFEST
    recorded: dict = {}
    if mpath.exists():
        old = shards.read_manifest(out)
        if old.get("name") != name or old.get("config", {}).get("render") != cfg_dict:
            raise BuildError(f"{out} holds another build ({old.get('name')!r} with other settings); "
                             "use another --out or delete it")
        for key, value in _resumed(strict_materials=strict_materials).items():
            default = declared_option(BuildOptions, key)[0].default
            was = old.get("config", {}).get(key, default)
            if (bool(was) if isinstance(default, bool) else was) != value:
                raise BuildError(f"{out} holds a build with {key}={was}; use another --out or the same setting")
        recorded = {s.get("file"): s for s in old.get("shards", []) if isinstance(s, dict)}
    else:
        foreign = _foreign_entries(out)
        if foreign:
            raise BuildError(f"{out}: holds files that are not of a build ({', '.join(foreign[:3])}"
                             f"{', ...' if len(foreign) > 3 else ''}); use an empty or new --out folder")
    shards.remove_leftovers(out)
    for extra in out.glob("shard-*.h5"):
        try:
            idx = int(extra.stem.split("-")[1])
        except ValueError:
            continue
        if idx >= len(chunks):
            log.warning("removing %s: not part of the plan", extra)
            extra.unlink()

    variant = select_variant()
    vinfo = variant_info()
    log.info("Mitsuba variant: %s", variant)
    # (workers on other hosts see the caps of this one)
    env = {k: os.environ[k] for k in ("DRJIT_LIBLLVM_PATH", *(c.env for c in limits.CAPS.values()))
           if k in os.environ}
    threads = worker_threads(jobs, scheduler)

    done: dict[int, dict] = {}
    for i, h in enumerate(hashes):
        info = _existing_shard(out / shards.shard_name(i), h, [r.key for r in chunks[i]],
                               recorded.get(shards.shard_name(i)))
        if info is not None:
            done[i] = info
    todo = [ShardTask(i, chunks[i], cfg_dict, build_seed, hashes[i], str(out), variant, env, strict_materials, photo,
                      threads) for i in range(len(chunks)) if i not in done]
    write = lambda complete: shards.write_manifest(out, make_manifest(  # noqa: E731
        name, entry, cfg_dict, build_seed, shard_size, refs, done, len(chunks), vinfo, source_root, complete,
        strict_materials, skipped, photo))
    write(not todo)
    if todo:
        log.info("%s: %d models in %d shards, %d to render (%d done)", name, len(refs), len(chunks),
                 sum(len(t.refs) for t in todo), len(done))
        _run(todo, jobs, backend, scheduler, progress, done, write,
             already=sum(len(chunks[i]) for i in done), total=len(refs), recycle=recycle)
        write(True)
    return shards.read_manifest(out)


#: what each worker of an external cluster evaluates before a build: this package's version,
#: or the error of importing it (run through the builtin ``eval``, which every worker can
#: unpickle: a worker that cannot unpickle a task breaks its connection and is restarted, so a
#: build whose tasks no worker can import would wait forever)
_WORKER_PROBE = "__import__('common.version', fromlist=['package_version']).package_version()"


#: seconds a build on an external cluster waits for its first worker
WORKER_WAIT = 30


def check_dask_workers(client) -> None:
    """Raise BuildError when no worker joins ``client``'s cluster within :data:`WORKER_WAIT`
    seconds, or naming the first worker that cannot import this package or runs another
    version of it."""
    from common.version import package_version

    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT)
    except TimeoutError:
        address = getattr(client.scheduler, "address", "the scheduler")
        raise BuildError(f"no Dask worker joined {address} within {WORKER_WAIT} s; start the workers "
                         f"first (dask worker {address})") from None
    ours = package_version()
    for address, got in sorted(client.run(eval, _WORKER_PROBE, on_error="return").items()):
        if isinstance(got, BaseException):
            raise BuildError(f"Dask worker {address} cannot import datagen ({type(got).__name__}: "
                             f"{' '.join(str(got).split())[:200]}); install this package on every worker")
        if got != ours:
            raise BuildError(f"Dask worker {address} runs datagen {got}, this build {ours}; "
                             "install the same version on every worker")


def _restart_dask_workers(client) -> None:
    """Restart the workers of a Dask cluster through their nannies (a worker without a nanny
    cannot be restarted: it is left running and the log says so)."""
    workers = list(client.scheduler_info(n_workers=-1)["workers"])
    try:
        client.restart_workers(workers, raise_for_error=True)
    except Exception as e:  # e.g. workers started with --no-nanny
        log.warning("Dask workers not recycled (%s: %s)", type(e).__name__, " ".join(str(e).split())[:200])
    else:
        log.info("recycled %d Dask workers", len(workers))


def _run(todo, jobs, backend, scheduler, progress, done, write, already, total, recycle=8):
    from joblib import Parallel, delayed, parallel_config
    from tqdm.auto import tqdm

    bar = tqdm(total=total, initial=already, unit="model", disable=not progress, desc="build",
               smoothing=0.1, dynamic_ncols=True)

    def consume(results):
        for info in results:
            done[info["index"]] = info
            bar.update(info["models"])
            if info["failures"]:
                bar.write(f"{info['file']}: {len(info['failures'])} model(s) failed: "
                          + "; ".join(f"{k}: {r}" for k, r in info["failures"][:3]))
            write(False)

    try:
        if backend == "loky":
            if jobs <= 1:
                consume(run_shard(t) for t in todo)
            else:
                from joblib.externals.loky import get_reusable_executor

                # recycle the worker processes every `recycle` shards each, so that whatever a
                # renderer leaks cannot accumulate over thousands of models
                step = jobs * max(int(recycle), 1)
                for i in range(0, len(todo), step):
                    with parallel_config(backend="loky", n_jobs=jobs):
                        consume(Parallel(return_as="generator_unordered")(
                            delayed(run_shard)(t) for t in todo[i:i + step]))
                    if i + step < len(todo):
                        get_reusable_executor().shutdown(wait=True, kill_workers=True)
        elif backend == "dask":
            from dask.distributed import Client, LocalCluster, as_completed

            def dask_batch(client, tasks):
                # the tasks go to the cluster's workers as they are (joblib's dask backend runs them
                # in this process when the cluster has a single thread); a lost worker's tasks are
                # rerun by the scheduler on the others
                consume(f.result() for f in as_completed(client.map(run_shard, tasks, pure=False)))

            if scheduler:
                # an external cluster: between batches of `recycle` shards per worker its workers
                # are restarted by their nannies (a lost worker's tasks go to the others)
                with Client(scheduler) as client:
                    check_dask_workers(client)
                    i = 0
                    while i < len(todo):
                        workers = list(client.scheduler_info(n_workers=-1)["workers"])
                        step = max(len(workers), 1) * max(int(recycle), 1)
                        dask_batch(client, todo[i:i + step])
                        i += step
                        if i < len(todo):
                            _restart_dask_workers(client)
            else:
                # a fresh local cluster every `recycle` shards per worker, as the loky workers are
                # replaced, so that whatever a renderer leaks cannot accumulate
                step = max(jobs, 1) * max(int(recycle), 1)
                for i in range(0, len(todo), step):
                    with LocalCluster(n_workers=max(jobs, 1), threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster, Client(cluster) as client:
                        dask_batch(client, todo[i:i + step])
        else:
            raise BuildError(f"unknown backend {backend!r} (loky, dask)")
    finally:
        bar.close()
