"""Example predictions of a pipeline folder: ``predict/example_<i>.npz`` (+ ``.ply``, ``.png``).

:func:`write_examples` runs the whole method on a few test models of a build and
writes, per example ``i``:

* ``example_<i>.ply``: the fused cloud (``cloud`` below);
* ``example_<i>.png``: :func:`recon.inference.image_to_cloud.figure` of the reconstruction;
* ``example_<i>.npz``: the arrays of :data:`EXAMPLE_KEYS`, the one layout that
  :func:`read_example` (and so ``pipelines.report``) reads;

and last ``examples.json`` (``[{file, key, category}]``), whose presence marks the
examples as written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.files import atomic_json, atomic_path

#: The arrays of an ``example_<i>.npz``: name -> what it holds. H, W: the input size; 8: the fixed views.
EXAMPLE_KEYS = {
    "rgb": "(H, W, 3) uint8: the input view",
    "mask": "(H, W) bool: its object mask",
    "coord_pred": "(H, W, 3) float32: the object coordinates the 2D-3D net predicts",
    "coord_gt": "(H, W, 3) float32: the ground-truth object coordinates of the input view",
    "part_depth": "(8, H, W) float32: depth of the partial views (the predicted cloud projected jointly)",
    "mdcn_depth": "(8, H, W) float32: the depth MDCN completes; shape (0,) without an MDCN run",
    "mtdcn_texture": "(8, H, W, 3) uint8: the texture MTDCN completes; shape (0,) without an MTDCN run",
    "view_depth": "(8, H, W) float32: the ground-truth depth of the fixed views",
    "cloud": "(M, 6) float32: the fused cloud, xyz object frame + rgb in [0, 1]: S_d+t, else S_dt, else P_d",
    "partial": "(N, 6) float32: the partial shape P_d",
    "gt_points": "(P, 6) float32: the ground-truth surface points",
    "key": "str: the model's key",
    "category": "str: its category",
}

#: The step that writes the examples, as a refusal names it.
WRITER = "the step that writes the examples (demo: predict; paper: examples-<task>)"


def pick_examples(categories: list[str], n: int) -> list[int]:
    """Indices of ``n`` items spread over the categories: the first of each category (sorted by
    name), then the second of each, and so on."""
    by_cat: dict[str, list[int]] = {}
    for i, c in enumerate(categories):
        by_cat.setdefault(str(c), []).append(i)
    order: list[int] = []
    while len(order) < n and any(by_cat.values()):
        for c in sorted(by_cat):
            if by_cat[c] and len(order) < n:
                order.append(by_cat[c].pop(0))
    return order


def write_examples(data, runs, out, n: int, view: int = 0, device="cpu") -> list[Path]:
    """Reconstruct input view ``view`` of ``n`` test models of the build ``data`` (:func:`pick_examples`)
    with the nets of the run folders ``runs``; write them into ``out`` (module docstring) and return
    the npz paths. Earlier ``example_*`` files in ``out`` are deleted first."""
    from common.ply import write_ply
    from recon.data.datasets import ModelRows
    from recon.inference.reconstructor import Reconstructor
    from recon.inference.image_to_cloud import figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for old in [*out.glob("example_*"), out / "examples.json"]:
        old.unlink(missing_ok=True)
    rows = ModelRows(data, split="test")
    order = pick_examples([rows.read(i, [])["category"] for i in range(len(rows))], n)
    rec = Reconstructor.from_runs([str(r) for r in runs], device=device, K=rows.K, extrinsics=rows.view_extrinsic)
    paths, index = [], []
    for j, i in enumerate(order):
        r = rows.read(i, ["rgb", "mask", "coord", "view_depth", "points"])
        rgb, mask = r["rgb"][view], r["mask"][view].astype(bool)
        res = rec.reconstruct(rgb, mask)
        method = next(m for m in ("S_d+t", "S_dt", "P_d") if m in res)
        cloud = res[method]
        base = out / f"example_{j}"
        with atomic_path(base.with_suffix(".ply")) as tmp:
            write_ply(tmp, cloud)
        with atomic_path(base.with_suffix(".png")) as tmp:
            figure(res, rgb, cloud, "S_d+t" if method == "S_d+t" else "P_d").save(tmp, format="PNG")
        arrays = {"rgb": rgb, "mask": mask, "coord_pred": res["coord"], "coord_gt": r["coord"][view].astype(np.float32),
                  "part_depth": res["part_depth"], "mdcn_depth": res.get("mdcn_depth", np.zeros(0)),
                  "mtdcn_texture": res.get("mtdcn_texture", np.zeros(0)), "view_depth": r["view_depth"],
                  "cloud": cloud, "partial": res["P_d"], "gt_points": r["points"],
                  "key": np.str_(r["key"]), "category": np.str_(r["category"])}
        with atomic_path(base.with_suffix(".npz")) as tmp:
            np.savez_compressed(tmp, **arrays)
        paths.append(base.with_suffix(".npz"))
        index.append({"file": base.name, "key": str(r["key"]), "category": str(r["category"])})
    atomic_json(out / "examples.json", index, indent=1, sort_keys=False)  # last: the examples are complete
    return paths


def read_example(path) -> dict:
    """The arrays of an example npz by :data:`EXAMPLE_KEYS` (``key`` and ``category`` as str).

    Raises ValueError (one line) for a file without every key of the layout, saying to rerun
    the step that writes the examples."""
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in EXAMPLE_KEYS if k not in z.files]
        if missing:
            raise ValueError(f"{path} is an example file of another layout (no {', '.join(missing)}); "
                             f"rerun {WRITER}")
        got = {k: z[k] for k in EXAMPLE_KEYS}
    got["key"], got["category"] = str(got["key"]), str(got["category"])
    return got
