"""The manifest of a build (``manifest.yaml``): its plan, the shards done, failures, degraded
models, the ray-cast agreement summed over the shards and the conventions."""

from __future__ import annotations

from common import camera
from common.version import package_version
from .. import shards
from ..sources.pix3d import kept_counts
from .workers import printable

PACKAGE_VERSION = package_version()


def make_manifest(plan, done: dict, variant_info: dict, complete: bool) -> shards.ModelManifest:
    """The manifest of ``plan`` (:class:`datagen.build.planning.BuildPlan`) with the shards ``done``
    (index -> info) and ``variant_info`` (:func:`datagen.mitsuba.variant_info`)."""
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
    for r in plan.refs:
        if printable(r.key) in failed:
            continue
        c = counts.setdefault(r.category, {})
        c[r.split] = c.get(r.split, 0) + 1
    agg = {}
    for k, lst in agreement.items():
        n = sum(x["n"] for x in lst)
        agg[k] = {"mean": float(sum(x["mean"] * x["n"] for x in lst) / n), "max": max(x["max"] for x in lst),
                  "min": min(x["min"] for x in lst), "n": n}
    K = camera.intrinsics(plan.render["resolution"])
    return shards.ModelManifest.model_validate({
        "schema_version": shards.SCHEMA_VERSION,
        "package_version": PACKAGE_VERSION,
        "name": plan.name,
        "description": plan.entry.get("description", ""),
        "complete": bool(complete),
        "config": {"render": plan.render, "seed": plan.seed, "shard_size": plan.shard_size,
                   "strict_materials": bool(plan.strict_materials),
                   **({"photo": plan.photo} if plan.photo is not None else {})},
        "conventions": {
            "frame": "object frame, bounding box centred, unit diagonal",
            "camera": "pinhole, OpenCV axes (x right, y down, z forward), world-to-camera [R|t]",
            "K": K.tolist(),
            "pixel": "pixel (u, v) covers [u, u+1) x [v, v+1); back-projection through (u+0.5, v+0.5)",
            "depth": "camera-space z, float32, 0 = empty",
            "fixed_views": camera.fixed_view_positions().tolist(),
            "input_views": {"distribution": "uniform in area on the sphere band", "distance": camera.CAMERA_DISTANCE,
                            "elevation_range": plan.render["elevation_range"],
                            "seed": "per model from build seed and key"},
        },
        "source": {**dict(plan.entry.get("source", {})),
                   **({"root": str(plan.source_root)} if plan.source_root else {})},
        "categories": plan.entry.get("categories", {}),
        "counts": counts,
        "mitsuba": variant_info,
        # the HDF5 filters of the shards' array datasets
        "compression": dict(shards.COMPRESSION),
        "shards_planned": len(plan.chunks()),
        "shards": [{k: done[i][k] for k in ("file", "rows", "sha256", "bytes")} for i in sorted(done)],
        "failures": failures,
        # models rendered with the default material (missing MTL or texture), with the reason
        "degraded": degraded,
        "raycast_agreement": agg,
        # source records the listing refused (Pix3D: bad fields, files or poses), one line each
        "skipped": [{"record": printable(str(w)), "reason": printable(str(r))} for w, r in plan.skipped],
        # Pix3D: the images kept per category, seen and unseen, beside the paper's totals
        **({"pix3d_images": kept_counts(plan.refs)} if plan.photo is not None else {}),
    })
