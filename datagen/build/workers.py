"""What a build worker runs: the models of one shard (:class:`ShardTask`) rendered and written
as one shard (:func:`run_shard`), the threads of its pools, its heap kept trim."""

from __future__ import annotations

import gc
import json
import os
import time
from dataclasses import dataclass

import numpy as np

from common import camera
from common.errors import InputError
from common.workers import trim_heap
from .. import shards
from ..render import add_check_columns, model_seed, render_model
from ..settings import RenderConfig
from .errors import BuildError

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
    from .. import mesh as meshlib

    extra = dict(ref.extra) if ref.extra else {}
    if ref.path is None:
        from ..procedural import make_shape

        m = make_shape(extra.get("category", ref.category), int(extra["index"]), int(extra.get("seed", 0)))
        return meshlib.normalise(meshlib.validate_mesh(m))
    return meshlib.prepare_mesh(ref.path, root=ref.root, strict_materials=strict_materials)


def add_mesh_columns(row: dict, mesh) -> dict:
    """The shard's per-model ``degraded`` dataset: the mesh's reasons joined by ``"; "``, empty when complete."""
    row["degraded"] = "; ".join(getattr(mesh, "degraded", ()))
    return row


def empty_shapes(cfg: RenderConfig, photo: bool = False) -> dict:
    """(shape, dtype) of every dataset of a build row of ``cfg``, for shards of no rows: the shard
    schema's model and check columns, and with ``photo`` those of a Pix3D photo row."""
    sizes = {"Vi": cfg.views, "H": cfg.resolution, "W": cfg.resolution, "P": cfg.points}
    return shards.schema.empty_shapes(shards.schema.MODEL_COLUMNS, sizes,
                                      ("model", "extra", "photo") if photo else ("model", "extra"))


def shard_attrs(cfg: RenderConfig, variant: str) -> dict:
    return {
        "K": camera.intrinsics(cfg.resolution),
        "view_extrinsic": camera.fixed_views(),
        "resolution": int(cfg.resolution),
        "mitsuba_variant": variant,
    }


def render_rows(refs, cfg: RenderConfig, build_seed: int, on_model=None, strict_materials: bool = False,
                photo: dict | None = None):
    """Render a list of ModelRefs; returns (rows, kept refs, failures [(key, reason)], stats list).

    Each row carries ``degraded`` (:func:`add_mesh_columns`); with ``strict_materials`` a model
    with a missing MTL or texture is a failure instead. A Pix3D ref (one with an ``image``)
    has its photograph as input view (:func:`datagen.sources.pix3d_photos.photo_row`, with ``photo``'s settings)."""
    from ..mesh import MeshError

    rows, kept, failures, stats = [], [], [], []
    for ref in refs:
        try:
            if ref.get("image") is not None:
                from ..sources.pix3d_photos import photo_row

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
    from ..mitsuba import select_variant
    from ..mitsuba.scene import freeze_long_lived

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
                            empty_shapes=empty_shapes(cfg, photo=task.photo is not None)) as w:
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
