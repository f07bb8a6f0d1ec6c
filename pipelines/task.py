"""The chain of one task folder: the steps of ``python -m pipelines demo`` and of each task of ``paper``.

A task folder (``OUT`` of the demo, ``OUT/A`` ... of the paper) holds ``data/`` (and
``data-unseen/``), ``runs/coord_good``, ``runs/coord_bad``, ``runs/mdcn``,
``runs/mtdcn``, ``stage2/``, ``eval/``, ``oracle/`` (and their ``-unseen`` twins),
``predict/`` and ``report.md``. :func:`task_steps` makes the list of steps that
fills it from a :class:`Task`; each step class here says how to run it, when it is
done and what it costs (``estimate``, from a :class:`Measured` of the paper's dry run).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .steps import Estimate, Step, load_state

def resolve_device(name: str) -> str:
    """The device name ``--device`` stands for (:func:`recon.device.resolve_device`)."""
    from recon.device import resolve_device as resolve

    return str(resolve(name, "--device"))


@dataclass
class Measured:
    """What the estimates of a plan are made from (measured by ``pipelines.plan.make_plan``).

    ``datasets``: {folder relative to ``root``: ``n_models``, ``n_train``, ``n_test``, ``views``,
    ``seconds_per_model``, ``stage2_bytes_per_row``, ``bytes``, ``build_seconds``}; ``nets``:
    {kind: ``train_seconds_per_item``, ``forward_seconds_per_item``, ``parameters``}; ``method``:
    ``projection_seconds``, ``fusion_seconds``, ``metric_seconds``; ``epochs`` of every training.
    """

    root: Path
    datasets: dict
    nets: dict
    method: dict
    epochs: int

    def dataset(self, folder: Path) -> dict | None:
        return self.datasets.get(Path(folder).relative_to(self.root).as_posix())

    @property
    def eval_seconds(self) -> float:
        """One test model through the method: the three nets, the projection, 2 fusions, 4 metric sets."""
        n, m = self.nets, self.method
        return (n["coord"]["forward_seconds_per_item"] + n["mdcn"]["forward_seconds_per_item"]
                + n["mtdcn"]["forward_seconds_per_item"] + m["projection_seconds"]
                + 2 * m["fusion_seconds"] + 4 * m["metric_seconds"])

    @property
    def oracle_seconds(self) -> float:
        return self.method["fusion_seconds"] + 2 * self.method["metric_seconds"]

    def checkpoint_bytes(self, kind: str) -> float:
        """model.ckpt + last.ckpt of a net (weights, Adam m, v)."""
        return self.nets[kind]["parameters"] * 4 * 4


def _n_test(measured: Measured, data: Path) -> int:
    d = measured.dataset(data)
    return d["n_test"] if d else 0


@dataclass(kw_only=True)
class Build(Step):
    """Build (or resume) a catalogue dataset into ``out`` (:func:`datagen.build.build`)."""

    out: Path
    dataset: str
    source_root: str | None = None
    source_type: str = "procedural"
    entry: dict | None = None
    """the catalogue entry as built (None: the catalogue's own)."""
    jobs: int = 1
    backend: str = "loky"
    scheduler: str | None = None
    limit: int | None = None
    optional: bool = False
    """skipped (and counted done) when the source lists no models for it."""

    def run(self):
        from datagen.build import build, plan
        from datagen.settings import BuildOptions
        from datagen.sources import catalogue_entry

        entry = self.entry or catalogue_entry(self.dataset)
        if self.optional and not plan(entry, self.source_root, self.limit)[3]:
            print(f"    {self.dataset}: the source lists no models of these categories; skipped "
                  f"(and the evaluations on {self.out})", flush=True)
            return
        build(self.dataset, self.out, BuildOptions(source_root=self.source_root, jobs=self.jobs, backend=self.backend,
                                                   scheduler=self.scheduler, limit=self.limit, entry=self.entry))

    def done(self) -> bool:
        from datagen import shards

        if not (self.out / shards.MANIFEST).is_file():
            return self.optional  # skipped for want of models
        return bool(shards.read_manifest(self.out).get("complete"))

    def estimate(self, measured: Measured) -> Estimate:
        d = measured.dataset(self.out)
        if not d["n_models"]:
            return Estimate(0, d["build_seconds"], d["bytes"], "no models in the source: skipped")
        return Estimate(d["n_models"], d["build_seconds"], d["bytes"],
                        f"{d['n_models']} models x {d['seconds_per_model']:.1f} s"
                        + (f" / {self.jobs} jobs" if self.jobs > 1 else ""))


@dataclass(kw_only=True)
class Train(Step):
    """Train one net (:func:`recon.train.loop.train`); a run that stops before its schedule ends is an error."""

    kind: str
    data: Path
    run_folder: Path
    views: str
    config: Callable[[], object]
    """the run's :class:`recon.train.config.TrainConfig` (made when the step runs)."""
    source: Path
    """the build the training data come from (the estimate's item counts)."""

    def run(self):
        from recon.train.loop import train

        res = train(self.kind, self.data, self.run_folder, self.config())
        if not res.get("finished"):
            raise RuntimeError(f"training {self.run_folder} stopped before the end of its schedule")

    def done(self) -> bool:
        return (self.run_folder / "model.ckpt").is_file()

    def estimate(self, measured: Measured) -> Estimate:
        d = measured.dataset(self.source)
        n = measured.nets[self.kind]
        if self.kind == "coord":
            per = d["views"] if self.views == "all" else 1
            n_train, n_test = d["n_train"] * per, d["n_test"] * per
        else:  # stage-2 rows: every input view of the train models, one row per test model
            n_train, n_test = d["n_train"] * d["views"], d["n_test"]
        per_epoch = n_train * n["train_seconds_per_item"] + n_test * n["forward_seconds_per_item"]
        return Estimate(n_train, per_epoch * measured.epochs, measured.checkpoint_bytes(self.kind),
                        f"{measured.epochs} epochs x ({n_train} items x {n['train_seconds_per_item']:.3g} s + "
                        f"{n_test} test items x {n['forward_seconds_per_item']:.3g} s)")


@dataclass(kw_only=True)
class Stage2(Step):
    """The stage-2 folder: partial views of the bad net (train split) and the good net (test split)."""

    data: Path
    good: Path
    bad: Path
    out: Path
    device: str = "cpu"

    def run(self):
        from recon.data.stage2_build import Stage2Options, make_stage2

        make_stage2(self.data, self.good, self.bad, self.out,
                    Stage2Options(device=resolve_device(self.device), overwrite=True, progress=True))

    def done(self) -> bool:
        from datagen import shards

        return (self.out / shards.MANIFEST).is_file()

    def estimate(self, measured: Measured) -> Estimate:
        d = measured.dataset(self.data)
        views = d["n_train"] * d["views"] * 2 + d["n_test"]  # bad net, good net (measured), test
        rows = d["n_train"] * d["views"] + d["n_test"]
        per = measured.nets["coord"]["forward_seconds_per_item"] + measured.method["projection_seconds"]
        return Estimate(rows, views * per, rows * d["stage2_bytes_per_row"],
                        f"{views} input views x {per:.3g} s (net + joint projection)")


@dataclass(kw_only=True)
class Evaluate(Step):
    """``recon evaluate`` of the runs on the test split of ``data``; with no runs, the oracle."""

    data: Path
    runs: list[Path]
    out: Path
    options: dict = field(default_factory=dict)
    """further fields of :class:`recon.evaluation.scoring.EvaluateOptions` (limit, icp_iterations, filter_ablation)."""
    device: str = "cpu"
    jobs: int = 1
    backend: str = "loky"
    scheduler: str | None = None
    optional: bool = False
    """skipped (and counted done) when ``data`` was not built."""

    @property
    def oracle(self) -> bool:
        return not self.runs

    def _skipped(self) -> bool:
        from datagen import shards

        return self.optional and not (self.data / shards.MANIFEST).is_file()

    def run(self):
        from recon.evaluation.scoring import EvaluateOptions, evaluate

        if self._skipped():
            print(f"    {self.data} was not built (no models); skipped", flush=True)
            return
        evaluate(self.data, list(self.runs), self.out,
                 EvaluateOptions(oracle=self.oracle, device=str(resolve_device(self.device)), jobs=self.jobs,
                                 backend=self.backend, scheduler=self.scheduler, **self.options))

    def done(self) -> bool:
        return (self.out / "metrics.json").is_file() or self._skipped()

    def estimate(self, measured: Measured) -> Estimate:
        n_test = _n_test(measured, self.data)
        per = measured.oracle_seconds if self.oracle else measured.eval_seconds
        workers = max(1, int(self.jobs)) if self.backend == "loky" or not self.scheduler else 1
        return Estimate(n_test, n_test * per / workers, 0.0, f"{n_test} test models x {per:.3g} s" + (
            " (fusion, 2 metric sets with ICP)" if self.oracle else
            " (nets, projection, 2 fusions, 4 metric sets with ICP)")
            + (f" / {workers} workers" if workers > 1 else ""))


@dataclass(kw_only=True)
class Examples(Step):
    """A few test models through the whole method (:func:`pipelines.examples.write_examples`)."""

    data: Path
    runs: list[Path]
    out: Path
    n: int
    device: str = "cpu"

    def run(self):
        from .examples import write_examples

        paths = write_examples(self.data, self.runs, self.out, self.n, device=resolve_device(self.device))
        print(f"    wrote {len(paths)} examples into {self.out}", flush=True)

    def done(self) -> bool:
        return (self.out / "examples.json").is_file()

    def estimate(self, measured: Measured) -> Estimate:
        n = min(self.n, _n_test(measured, self.data))
        t = measured.eval_seconds
        return Estimate(n, n * t, 0.0, f"{n} test models x {t:.3g} s")


@dataclass(kw_only=True)
class Report(Step):
    """``report.md`` of the task folder (:func:`pipelines.report.write_report`), with the timings of the
    task's own steps (``steps``) from the pipeline's state.json."""

    folder: Path
    pipeline: Path
    """the pipeline's output folder (its state.json)."""
    steps: list[str]
    title: str | None = None
    extra: Callable[[], list[str]] | None = None
    """markdown appended as a last section (made when the step runs)."""
    always: bool = False
    """rewritten on every run (else skipped once report.md exists)."""

    def run(self):
        from .report import write_report

        self.folder.mkdir(parents=True, exist_ok=True)
        recorded = load_state(self.pipeline).get("steps") or {}
        state = {"steps": {k: v for k, v in recorded.items() if k in self.steps}}
        path = write_report(self.folder, title=self.title, state=state, extra=self.extra() if self.extra else None)
        print(f"    wrote {path}", flush=True)

    def done(self) -> bool:
        return not self.always and (self.folder / "report.md").is_file()


@dataclass
class Dataset:
    """A build of a task: ``sub`` is its folder in the task folder (``data`` is the task's own data,
    a second one is evaluated on too)."""

    sub: str
    name: str
    source_root: str | None = None
    source_type: str = "procedural"
    entry: dict | None = None


@dataclass
class Task:
    """What :func:`task_steps` makes a task folder's steps from."""

    root: Path
    """the pipeline's output folder (state.json)."""
    folder: str
    """the task's folder under ``root`` ("" for the demo)."""
    label: str
    """the task's label: the step names' suffix and the plan's task column ("" for the demo: no suffix)."""
    datasets: list[Dataset]
    train_config: Callable[[str, str, str], object] | None = None
    """``(kind, views, role) -> TrainConfig`` (role: good, bad, mdcn, mtdcn); None: no training,
    the nets are those of ``nets_from``."""
    nets_from: str | None = None
    """folder under ``root`` of a task whose runs this one evaluates."""
    jobs: int = 1
    backend: str = "loky"
    scheduler: str | None = None
    limit: int | None = None
    device: str = "cpu"
    evaluate_options: dict = field(default_factory=dict)
    oracle_options: dict = field(default_factory=dict)
    n_examples: int = 4
    names: dict = field(default_factory=dict)
    """role -> step name where it is not the role itself. The roles, in order: build, build-unseen,
    train-coord-good, train-coord-bad, stage2, train-mdcn, train-mtdcn, evaluate, evaluate-unseen,
    oracle, oracle-unseen, examples, report (``-unseen``: of a second build ``data-unseen``); a
    step's name is ``names.get(role, role)``, then ``-<label>`` when the task has a label."""
    help: dict = field(default_factory=dict)
    """role -> help line where it is not the generated one."""
    report_title: str | None = None
    report_extra: Callable[[], list[str]] | None = None
    report_always: bool = False

    @property
    def path(self) -> Path:
        return self.root / self.folder


def task_steps(t: Task) -> list[Step]:
    """The steps of task ``t`` in order: builds, the good and bad 2D-3D nets, stage 2, MDCN, MTDCN
    (with ``train_config``), evaluations and oracles on every build, examples and the report."""
    where = (t.folder + "/") if t.folder else ""
    runs = (t.root / t.nets_from if t.nets_from else t.path) / "runs"
    nets = [runs / "coord_good", runs / "mdcn", runs / "mtdcn"]
    data = t.path / t.datasets[0].sub
    steps: list[Step] = []

    def name(role):
        return t.names.get(role, role) + (f"-{t.label}" if t.label else "")

    def add(cls, role, help, **kw):
        steps.append(cls(name=name(role), help=t.help.get(role, help), task=t.label, **kw))

    for i, d in enumerate(t.datasets):
        add(Build, f"build{d.sub[len('data'):]}", f"build {d.name} into {where}{d.sub}",
            out=t.path / d.sub, dataset=d.name, source_root=d.source_root, source_type=d.source_type,
            entry=d.entry, jobs=t.jobs, backend=t.backend, scheduler=t.scheduler, limit=t.limit, optional=i > 0)
    if t.train_config is not None:
        def coord(role, views, what):
            add(Train, f"train-coord-{role}", f"train the {role} 2D-3D net ({what} per model)", kind="coord",
                data=data, run_folder=runs / f"coord_{role}", views=views, source=data,
                config=lambda: t.train_config("coord", views, role))

        coord("good", "all", "every input view")
        coord("bad", "one", "one input view")
        add(Stage2, "stage2", "partial views of the good and bad nets (stage-2 data)", data=data,
            good=runs / "coord_good", bad=runs / "coord_bad", out=t.path / "stage2", device=t.device)
        for kind in ("mdcn", "mtdcn"):
            add(Train, f"train-{kind}", f"train {kind.upper()} on the stage-2 views", kind=kind,
                data=t.path / "stage2", run_folder=runs / kind, views="all", source=data,
                config=lambda kind=kind: t.train_config(kind, "all", kind))
    workers = dict(jobs=t.jobs, backend=t.backend, scheduler=t.scheduler)
    for d in t.datasets:
        suffix = d.sub[len("data"):]
        add(Evaluate, f"evaluate{suffix}", f"evaluate on the test split of {where}{d.sub}", data=t.path / d.sub,
            runs=nets, out=t.path / f"eval{suffix}", options=t.evaluate_options, device=t.device,
            optional=bool(suffix), **workers)
    for d in t.datasets:
        suffix = d.sub[len("data"):]
        add(Evaluate, f"oracle{suffix}", f"oracle (ground-truth views) on {where}{d.sub}", data=t.path / d.sub,
            runs=[], out=t.path / f"oracle{suffix}", options=t.oracle_options, device=t.device,
            optional=bool(suffix), **workers)
    add(Examples, "examples", f"example predictions into {where}predict", data=data, runs=nets,
        out=t.path / "predict", n=t.n_examples, device=t.device)
    add(Report, "report", f"write {where}report.md", folder=t.path, pipeline=t.root,
        steps=[s.name for s in steps] + [name("report")], title=t.report_title, extra=t.report_extra,
        always=t.report_always)
    return steps
