"""One model's figures (:class:`Scorer`: every method's cloud against each ground-truth set, the
2D-3D net's coordinate error, the filter ablation) and the report's summaries of many models'
(:class:`Tally`). A model's record is plain data (JSON), so that the evaluation's workers can
write it where the parent (or a rerun) reads it back (:mod:`recon.evaluation.records`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from recon.evaluation.report import GROUPS, aggregate, coord_summary, group_of
from recon.inference.reconstructor import fusion_for_resolution, oracle as fuse_oracle
from recon.ops import metrics


@dataclass(kw_only=True)
class Scorer:
    """How one model's clouds are scored (picklable: it goes to the evaluation's workers)."""

    methods: list[str]             # table columns, in order
    gt_points: dict                # ground-truth set -> its point count (points_1024 first on Pix3D)
    view: int                      # the input view
    cats: object                   # the manifest's categories (seen / unseen)
    metric_options: dict           # keyword arguments of metrics.evaluate_cloud
    coord_error: bool = False      # also score the predicted coordinates
    ablation: list = field(default_factory=list)  # [(name, FusionConfig)] fused from the ground-truth views
    ablation_views: tuple = ()     # (K, extrinsics, scale_fusion) of that fusion
    icp_reference: str | None = None  # the ground-truth set ICP aligns onto (None: each scored)

    def columns(self, oracle: bool) -> list[str]:
        """The model columns the scoring reads (``oracle``: the oracle's clouds are scored too)."""
        cols = ["rgb", "mask"] + list(self.gt_points)
        if self.coord_error and not oracle:
            cols += ["coord", "coord_mask"]
        if oracle or self.ablation:
            cols += ["view_depth", "view_texture"]
        if oracle:
            cols += ["coord", "coord_mask"]
        return cols

    def score(self, it: dict, clouds: dict) -> dict:
        """The record of one model ``it`` (a model row) with ``clouds`` (method -> cloud, and
        ``_coord`` the predicted coordinates): ``key``, ``rows`` (ground-truth set -> one row per
        method), ``coord`` (the coordinate error's row or None), ``ablation`` (name -> row)."""
        view = self.view
        base = {"key": it["key"], "category": it["category"], "group": group_of(it["category"], self.cats),
                "split": it["split"], "view": view}
        coord = None
        if self.coord_error and "_coord" in clouds:
            both = it["coord_mask"][view].astype(bool) & it["mask"][view].astype(bool)
            d = np.linalg.norm(clouds["_coord"].astype(np.float64) - it["coord"][view].astype(np.float64), axis=-1)
            coord = {**base, "coord_error": float(d[both].mean()) if both.any() else None, "pixels": int(both.sum())}
            base["coord_error"] = coord["coord_error"]
        figures = _Figures(self, it)
        rows = {g: [{**base, "method": m, "gt_points": self.gt_points[g], **figures(clouds[m], g)}
                    for m in self.methods] for g in self.gt_points}
        ablation = {}
        for name, cfg in self.ablation:
            K, E, scale = self.ablation_views
            eff = fusion_for_resolution(cfg, it["rgb"].shape[2]) if scale else cfg
            ablation[name] = {**base, "method": name,
                              **figures(fuse_oracle(it["view_depth"], it["view_texture"], K, E, eff))}
        return {"key": it["key"], "rows": rows, "coord": coord, "ablation": ablation}


class _Figures:
    """The figures of one model's clouds, each geometry evaluated once: they depend on the xyz
    only, so S_d is S_d+t without colour and the ablation's default filters give the oracle's
    cloud again; on Pix3D each cloud is aligned once onto the dense set (the authors')."""

    def __init__(self, scorer: Scorer, it: dict):
        self.scorer, self.it = scorer, it
        self.done, self.aligned = [], []

    def align(self, xyz):
        """``xyz`` aligned once onto the reference set (the authors' evaluation), or None."""
        s = self.scorer
        if s.icp_reference is None or not s.metric_options["icp"] or not len(xyz):
            return None
        for x, a in self.aligned:
            if x.shape == xyz.shape and np.array_equal(x, xyz):
                return a
        o = s.metric_options
        a = metrics.icp(xyz, self.it[s.icp_reference], max_iterations=o["icp_iterations"],
                        sample=o["icp_sample"], nn=o.get("nn"))[2]
        self.aligned.append((xyz, a))
        return a

    def __call__(self, cloud, gt_name="points") -> dict:
        xyz = np.asarray(cloud)[:, :3]
        for x, g, f in self.done:
            if g == gt_name and x.shape == xyz.shape and np.array_equal(x, xyz):
                return f
        f = metrics.evaluate_cloud(cloud, self.it[gt_name], aligned=self.align(xyz), **self.scorer.metric_options)
        self.done.append((xyz, gt_name, f))
        return f


class Tally:
    """Model records (:meth:`Scorer.score`, in the models' order) and their summaries."""

    def __init__(self, scorer: Scorer, means: tuple = ({}, {})):
        self.scorer = scorer
        self.methods, self.gt_points = scorer.methods, scorer.gt_points
        self.means = means                         # (kinds, weights) of aggregate
        self.keys: list[str] = []
        self.records: list[dict] = []              # against ``points``, and the ablation's clouds
        self.by_gt: dict[str, list[dict]] = {g: [] for g in self.gt_points}
        self.coord_records: list[dict] = []
        self.ablation_records: dict[str, list[dict]] = {name: [] for name, _ in scorer.ablation}

    def add(self, record: dict) -> None:
        """Take one model's record."""
        self.keys.append(record["key"])
        if record["coord"] is not None:
            self.coord_records.append(record["coord"])
        for g in self.gt_points:
            self.by_gt[g].extend(record["rows"][g])
        self.records.extend(record["rows"]["points"])
        for name in self.ablation_records:
            row = record["ablation"][name]
            self.ablation_records[name].append(row)
            self.records.append({**row, "method": f"oracle/{name}"})

    def figures(self, names: list[str]) -> dict:
        """The report's summaries: ``groups``, ``gt_points``, and ``groups_by_gt``,
        ``coord_error``, ``filter_ablation`` where they apply."""
        kinds, weights = self.means
        out = {"groups": aggregate([r for r in self.records if r["method"] in self.methods], self.methods, names,
                                   kinds, weights),
               "gt_points": dict(self.gt_points)}
        if len(self.gt_points) > 1:
            out["groups_by_gt"] = {g: aggregate(self.by_gt[g], self.methods, names, kinds, weights)
                                   for g in self.gt_points}
        if self.coord_records:
            out["coord_error"] = coord_summary(self.coord_records)
        if self.ablation_records:
            out["filter_ablation"] = {
                name: {g: v["means"]["categories"][name]
                       for g, v in aggregate(recs, [name], names, {g: "categories" for g in GROUPS}).items()}
                for name, recs in self.ablation_records.items()}
        return out

    def csv_records(self) -> list[dict]:
        """metrics.csv's rows: every (model, method) against each ground-truth point set."""
        return self.by_gt["points_1024"] + self.records if len(self.gt_points) > 1 else self.records
