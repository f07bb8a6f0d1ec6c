"""The completion nets' training data from a good and a bad 2D-3D net (:func:`make_stage2`; the
command line: ``python -m recon stage2``, :mod:`recon.commands.stage2`).

The paper's scheme (supplementary, "two-stage training"): the completion nets are
trained on partial views made by a 2D-3D net from *training* images, but at test
time they see partial views made from *test* images, where the net is worse. A
"bad" net B (trained on 1 view per model) makes the training inputs and a "good"
net G (8 views per model) the test inputs, so that B on train looks like G on test.

For every source model row and chosen input view: the net predicts the object
coordinates of the input RGB, the input silhouette ``mask`` selects the pixels,
:func:`recon.ops.geometry.joint_texture_shape_mapping` turns them into a coloured
partial cloud coloured by the input RGB, and :func:`recon.ops.geometry.joint_projection`
(U = 5) renders it into the 8 fixed views: ``part_depth``, ``part_texture``. The
ground truth ``view_depth`` / ``view_texture`` of the model is copied beside it.

Rows: the train split gives one stage-2 row per (model, input view) (``train_views
="all"``, the default: eight times more completion-net training data than one view
per model, and every input pose the 2D-3D net was trained on); the other splits
(val, test) give one row per model from input view 0 (``eval_views="one"``, the
paper's one input image per test model). Train rows use the bad net, the others
the good net.

The manifest records the source folder, the run folders and the measured gap
(``gap``): for the partial views of train-with-B, train-with-G (measured, not
written) and each evaluation split with G: the mean absolute depth error of
``part_depth`` against ``view_depth`` on pixels non-empty in both, the fraction
of ground-truth pixels covered, the fraction of partial pixels where the ground
truth is empty, and the 2D-3D net's mean absolute coordinate error. ``with_scheme``
is test(G) minus train(B) and ``without_scheme`` test(G) minus train(G): the
scheme works when the first is nearer zero than the second.

Shards are written atomically (:func:`datagen.shards.write_shard`) and the
manifest last, so a folder with a manifest is complete.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from dataclasses import dataclass

from datagen import shards
from common.errors import InputError
from common.options import option
from datagen.shards import STAGE2_COLUMNS, STAGE2_SCHEMA_VERSION, ShardError
from common.files import check_folder, check_writable, folder_lock, remove_temporaries
from common.version import package_version

from recon.device import device_option, resolve_device
from recon.data.datasets import MODEL_COLUMNS, ModelRows
from recon.ops.geometry import MAX_U, u_option
from recon.inference.reconstructor import partial_views, predict_coords
from common.plain import to_plain
from common.progress import Progress, check_every, progress_option
from recon.train.runs import load_run

log = logging.getLogger(__name__)

_READ = ("rgb", "mask", "coord", "coord_mask", "view_depth", "view_texture")
assert set(_READ) <= set(MODEL_COLUMNS)


def load_net(run_dir, device):
    """The 2D-3D net of a run folder in eval mode and its meta (:func:`recon.train.runs.load_run`
    with ``kind="coord"``)."""
    return load_run(run_dir, device, kind="coord")


class GapMeter:
    """Accumulates the partial-view error figures of one (split, net) pair."""

    def __init__(self):
        self.abs_sum = 0.0
        self.n_both = 0
        self.n_gt = 0
        self.n_covered = 0
        self.n_part = 0
        self.n_spurious = 0
        self.coord_abs = 0.0
        self.n_coord = 0
        self.rows = 0

    def add(self, part_depth, view_depth, pred_coord=None, gt_coord=None, coord_mask=None) -> None:
        """(B, 8, H, W) partial and GT depth; optional (B, 3, H, W) predicted / GT coords and (B, H, W) mask."""
        p = np.asarray(part_depth, dtype=np.float64)
        g = np.asarray(view_depth, dtype=np.float64)
        pv, gv = p > 0, g > 0
        both = pv & gv
        self.abs_sum += float(np.abs(p - g)[both].sum())
        self.n_both += int(both.sum())
        self.n_gt += int(gv.sum())
        self.n_covered += int(both.sum())
        self.n_part += int(pv.sum())
        self.n_spurious += int((pv & ~gv).sum())
        self.rows += p.shape[0]
        if pred_coord is not None:
            m = np.asarray(coord_mask, dtype=bool)[:, None].repeat(3, axis=1)
            d = np.abs(np.asarray(pred_coord, np.float64) - np.asarray(gt_coord, np.float64))
            self.coord_abs += float(d[m].sum())
            self.n_coord += int(m.sum())

    def figures(self) -> dict:
        def ratio(a, b):
            return float(a / b) if b else None

        return {
            "rows": int(self.rows),
            "depth_mae": ratio(self.abs_sum, self.n_both),
            "coverage": ratio(self.n_covered, self.n_gt),
            "spurious": ratio(self.n_spurious, self.n_part),
            "coord_l1": ratio(self.coord_abs, self.n_coord),
        }


def _difference(a: dict | None, b: dict | None) -> dict | None:
    if not a or not b:
        return None
    out = {}
    for k in ("depth_mae", "coverage", "spurious", "coord_l1"):
        out[k] = None if a.get(k) is None or b.get(k) is None else float(a[k] - b[k])
    return out


def _views_of(mode: str, n_views: int) -> list[int]:
    if mode == "all":
        return list(range(n_views))
    if mode == "one":
        return [0]
    raise ValueError(f"views must be 'all' or 'one', got {mode!r}")


VIEW_MODES = ("all", "one")


@dataclass(kw_only=True)
class Stage2Options:
    """The settings of :func:`make_stage2`, each also an option of ``python -m recon stage2`` (but
    ``progress``, which the command turns on); the command's folders are
    :class:`recon.commands.stage2.Stage2Command`."""

    U: int = u_option()
    batch_size: int = option(16, range=(1, 4096), unit="input views", help="input views per network call")
    rows_per_shard: int = option(32, range=(1, 100_000), unit="rows", help="stage-2 rows per shard")
    device: str = device_option("auto")
    train_views: str = option("all", choices=VIEW_MODES, help="input views per train model (one: view 0)")
    eval_views: str = option("one", choices=VIEW_MODES, help="input views per val/test model (one: view 0)")
    measure_good_on_train: bool = option(True, flag="--no-good-on-train", negate=True,
                                         help="also run the good net on the train inputs to measure the gap "
                                              "without the scheme")
    overwrite: bool = option(False, help="replace an existing dataset in --out")
    progress: bool = option(False, cli=False, help="show the progress (a tqdm bar on a terminal, else a log "
                                                   "line every progress_every seconds)")
    progress_every: float = progress_option()


def make_stage2(data, good_run, bad_run, out, options: Stage2Options | None = None) -> shards.Stage2Manifest:
    """Write a stage-2 folder from a model build and two 2D-3D runs; return its manifest.

    Args:
        data: model build folder (manifest + shards).
        good_run, bad_run: run folders of the good (G) and bad (B) 2D-3D nets, loaded
            with :func:`load_net`. B makes the train rows, G the val/test rows.
        out: output folder (created; must not hold a stage-2 folder unless ``options.overwrite``).
        options: :class:`Stage2Options` (default ``Stage2Options()``): ``U``, the sub-pixel
            buffer size of the joint projection; ``device`` (:func:`recon.device.resolve_device`);
            ``batch_size``, input views per network call; ``rows_per_shard``; ``train_views``,
            ``eval_views``: ``"all"`` input views or ``"one"`` (view 0) for the train split and
            for the other splits; ``measure_good_on_train``: also run G on the train inputs to
            measure the gap without the scheme (figures only; nothing written); ``progress``
            (:class:`common.progress.Progress`: a tqdm bar on a terminal, else a log line every
            ``progress_every`` seconds).

    Returns:
        The manifest (:class:`datagen.shards.Stage2Manifest`) also written to ``out/manifest.yaml``; ``gap`` holds
        the figures described in the module docstring.
    """
    o = Stage2Options() if options is None else options
    data, out = Path(data), Path(out)
    _check_folders(data, out, o.overwrite)
    if int(o.U) != o.U or not 1 <= o.U <= MAX_U:
        raise InputError("--U", f"must be an integer in 1..{MAX_U}, got {o.U}")
    for name, v in (("--batch-size", o.batch_size), ("--rows-per-shard", o.rows_per_shard)):
        if int(v) != v or v < 1:
            raise InputError(name, f"must be a positive integer, got {v}")
    if not o.overwrite and (list(out.glob("shard-*.h5*")) or (out / shards.MANIFEST).exists()):
        raise InputError(out, "already holds a dataset (pass overwrite=True / --overwrite)")
    device = resolve_device(o.device)
    progress_every = check_every(o.progress_every)
    for name, mode in (("--train-views", o.train_views), ("--eval-views", o.eval_views)):
        if mode not in VIEW_MODES:
            raise InputError(name, f"must be 'all' or 'one', got {mode!r}")
    settings = {"U": int(o.U), "batch_size": int(o.batch_size), "rows_per_shard": int(o.rows_per_shard),
                "train_views": o.train_views, "eval_views": o.eval_views,
                "measure_good_on_train": bool(o.measure_good_on_train), "device": str(device)}

    src = ModelRows(data, split=None)
    nets, metas = {}, {}
    nets["good"], metas["good"] = load_net(good_run, device)
    if Path(bad_run).resolve() == Path(good_run).resolve():
        nets["bad"], metas["bad"] = nets["good"], metas["good"]
    else:
        nets["bad"], metas["bad"] = load_net(bad_run, device)
    for m in nets.values():
        m.eval()

    # every input is checked: from here on the output folder is written, under its lock
    with folder_lock(out, "recon stage2"):
        remove_temporaries(out)
        for p in list(out.glob("shard-*.h5*")) + [out / shards.MANIFEST]:
            p.unlink(missing_ok=True)
        return _write_stage2(src, nets, metas, data, good_run, bad_run, out, settings, device,
                             (o.progress, progress_every))


def _check_folders(data: Path, out: Path, overwrite: bool) -> None:
    check_folder(data, what="data folder")
    if not (data / shards.MANIFEST).is_file():
        raise InputError(data, f"holds no {shards.MANIFEST} (not a dataset folder)")
    check_writable(out)
    if out.resolve() == data.resolve():
        raise InputError(out, "the output folder must differ from the source folder")


def _is_train(split) -> bool:
    """Rows of the train split, and rows of an unreadable shard (split None): tried as train
    rows, they end up as failures when their shard cannot be read."""
    return split in ("train", None)


class _Passes:
    """The nets on batches of input views: the partial views, the gap figures and the rows.

    A batch's train views go through the bad net, the others through the good net, and with
    ``measure_good_on_train`` the train views also through the good net (figures only).
    """

    def __init__(self, nets: dict, K, E, settings: dict, device, writer: shards.ShardWriter):
        self.nets, self.K, self.E, self.device, self.writer = nets, K, E, device, writer
        self.U = settings["U"]
        self.measure_good_on_train = settings["measure_good_on_train"]
        self.meters: dict[str, GapMeter] = {}
        self.counts: dict[str, int] = {}

    def views_per_item(self, split) -> int:
        """Net passes an input view of ``split`` takes (the progress bar counts them)."""
        return 2 if _is_train(split) and self.measure_good_on_train else 1

    def run(self, batch: list[dict]) -> int:
        """Process ``batch`` (items of :func:`_view_item`); return the number of passes done."""
        rgb = np.stack([b["rgb"] for b in batch])
        mask = np.stack([b["mask"] for b in batch])
        train = [_is_train(b["split"]) for b in batch]
        roles = ["bad" if t else "good" for t in train]
        passes = sorted(set(roles)) + (["good_on_train"] if self.measure_good_on_train and any(train) else [])
        done = 0
        for p in passes:
            sel = [j for j, t in enumerate(train) if t] if p == "good_on_train" else \
                [j for j, r in enumerate(roles) if r == p]
            net = self.nets["good" if p == "good_on_train" else p]
            coords = predict_coords(net, rgb[sel], self.device)
            pd, pt = partial_views(coords, rgb[sel], mask[sel], self.K, self.E, self.U, self.device)
            c = coords.transpose(0, 3, 1, 2)
            for jj, j in enumerate(sel):
                self._add(p, batch[j], pd[jj:jj + 1], pt[jj], c[jj:jj + 1])
            done += len(sel)
        return done

    def _add(self, p: str, b: dict, pd, pt, c) -> None:
        split = b["split"] or "train"
        name = f"{split}_good" if p in ("good", "good_on_train") else f"{split}_bad"
        gt_coord = b["coord"].astype(np.float32).transpose(2, 0, 1)[None]
        self.meters.setdefault(name, GapMeter()).add(pd, b["view_depth"][None], c, gt_coord, b["coord_mask"][None])
        if p == "good_on_train":
            return
        self.writer.add(b["key"], b["category"], split, view=b["view"],
                        source_row=b["row"], part_depth=pd[0], part_texture=pt,
                        view_depth=b["view_depth"], view_texture=b["view_texture"])
        self.counts[split] = self.counts.get(split, 0) + 1


def _view_item(r: dict, v: int) -> dict:
    """Input view ``v`` of source row ``r`` (a :meth:`ModelRows.read` dict) with its targets."""
    return {"rgb": r["rgb"][v], "mask": r["mask"][v], "coord": r["coord"][v], "coord_mask": r["coord_mask"][v],
            "view_depth": r["view_depth"], "view_texture": r["view_texture"], "key": r["key"],
            "category": r["category"], "split": r["split"], "view": v, "row": r["row"]}


def _write_stage2(src, nets, metas, data, good_run, bad_run, out, settings, device, progress) -> shards.Stage2Manifest:
    """The work of :func:`make_stage2` once every input is checked and ``out`` is locked
    (``progress``: (on, seconds between two lines))."""
    # work: (position in src, split, input views)
    jobs = []
    for i in range(len(src)):
        split = src.index.splits[int(src.rows[i])]
        mode = settings["train_views"] if _is_train(split) else settings["eval_views"]
        jobs.append((i, split, _views_of(mode, src.n_views)))
    attrs = {"K": src.K, "view_extrinsic": src.view_extrinsic, "U": settings["U"], "kind": "stage2",
             "stage2_schema_version": STAGE2_SCHEMA_VERSION}
    res = src.index.attrs.get("resolution")
    if res is not None:
        attrs["resolution"] = res
    writer = shards.ShardWriter(out, settings["rows_per_shard"], attrs,
                                dtypes={k: dtype for k, (dtype, _) in STAGE2_COLUMNS.items()})
    passes = _Passes(nets, src.K, src.view_extrinsic, settings, device, writer)
    failures = []
    bar = Progress("stage2", sum(len(v) * passes.views_per_item(s) for _, s, v in jobs), "view",
                   enabled=progress[0], every=progress[1])
    try:
        pending: list[dict] = []
        for i, split, views in jobs:
            try:
                r = src.read(i, _READ)
            except ShardError as e:
                g = int(src.rows[i])
                log.warning("stage2: skipping source row %d: %s", g, e)
                failures.append({"row": g, "key": src.index.keys[g], "reason": str(e)})
                bar.update(len(views) * passes.views_per_item(split))
                continue
            for v in views:
                pending.append(_view_item(r, v))
                if len(pending) >= settings["batch_size"]:
                    bar.update(passes.run(pending))
                    pending = []
        if pending:
            bar.update(passes.run(pending))
        writer.flush()
    finally:
        bar.close()

    manifest = shards.Stage2Manifest.model_validate({
        "schema_version": shards.SCHEMA_VERSION,
        "stage2_schema_version": STAGE2_SCHEMA_VERSION,
        "kind": "stage2",
        "package_version": package_version(),
        "source": {
            "data": str(data.resolve()),
            "data_manifest_sha256": shards.sha256_file(data / shards.MANIFEST),
            "good_run": str(Path(good_run).resolve()),
            "bad_run": str(Path(bad_run).resolve()),
            "good_meta": to_plain(metas["good"], unknown="str"),
            "bad_meta": to_plain(metas["bad"], unknown="str"),
        },
        "config": settings,
        "layout": ("train split: one row per (model, input view) from the bad net; other splits: "
                   "one row per model (views per eval_views) from the good net"),
        "columns": {k: v[1] for k, v in STAGE2_COLUMNS.items()},
        "categories": to_plain(src.index.manifest.get("categories", []), unknown="str"),
        "conventions": "docs/DESIGN.md",
        "rows": passes.counts,
        "gap": _gap({k: m.figures() for k, m in sorted(passes.meters.items())}),
        "shards": writer.entries,
        "compression": dict(shards.COMPRESSION),
        "failures": failures,
    })
    shards.write_manifest(out, manifest)
    log.info("stage2: wrote %d rows in %d shards to %s", sum(passes.counts.values()), len(writer.entries), out)
    return manifest


def _gap(figures: dict) -> dict:
    """The manifest's ``gap``: the figures per (split, net), their definitions, and the gaps
    with and without the scheme."""
    eval_split = "test" if "test_good" in figures else ("val" if "val_good" in figures else None)
    ref = figures.get(f"{eval_split}_good") if eval_split else None
    return {
        "definition": {
            "depth_mae": "mean |part_depth - view_depth| over pixels non-empty in both (object units)",
            "coverage": "fraction of non-empty view_depth pixels that are non-empty in part_depth",
            "spurious": "fraction of non-empty part_depth pixels where view_depth is empty",
            "coord_l1": "mean absolute error of the predicted object coordinates on coord_mask pixels",
            "with_scheme": f"{eval_split}_good minus train_bad",
            "without_scheme": f"{eval_split}_good minus train_good (train_good is measured, not written)",
        },
        "figures": figures,
        "with_scheme": _difference(ref, figures.get("train_bad")),
        "without_scheme": _difference(ref, figures.get("train_good")),
    }
