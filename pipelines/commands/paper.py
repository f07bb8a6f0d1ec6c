"""``python -m pipelines paper``: the paper's protocol end to end, with the ``paper`` preset.

The command line of :mod:`pipelines.paper` (the tasks and their steps). ``--only STEP`` runs
one step, ``--from STEP`` starts there; rerunning the same command resumes (builds and
trainings resume by themselves, finished steps are skipped). ``--dry-run`` prints the plan:
the datasets with their model counts from the real source listing, the sizes on disk and the
time of every step on this machine, extrapolated from measuring a few renders and training
steps (:func:`pipelines.plan.make_plan`), and writes it to ``OUT/plan.json``.
"""

from __future__ import annotations

import logging
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

from common.errors import ArgumentParser, run_command, setup_logging
from common.files import atomic_json, check_folder, check_writable
from common.options import add_options, from_args, option

from ..paper import PaperConfig, make_steps
from ..plan import format_plan, make_plan
from ..steps import check_steps, run_steps
from ..task import resolve_device


@dataclass
class PaperRun:
    """What one ``python -m pipelines paper`` command does with its folder (options besides :class:`PaperConfig`)."""

    fresh: bool = option(False, help="delete what an earlier run wrote into --out and start over "
                                     "(refused when the folder holds anything else)")
    dry_run: bool = option(False, help="print the plan with measured estimates; build nothing")


@dataclass
class StepChoice:
    """Which steps one ``python -m pipelines paper`` command runs."""

    only: str | None = option(None, metavar="STEP", default_text="every step", help="run only this step")
    start: str | None = option(None, flag="--from", metavar="STEP", default_text="the first step",
                               help="start at this step")
    list: bool = option(False, help="list the steps and exit")


#: What a paper folder holds besides ``state.json`` (``--fresh`` deletes a folder holding only these).
PAPER_LAYOUT = ("A", "B", "C", "paper.md", "plan.json")


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="python -m pipelines paper", description=__doc__.split("\n\n")[0])
    # in this order, an ambiguous prefix (--d, --l, --o) lists its matches as it always did
    for options in (PaperRun, PaperConfig, StepChoice):
        add_options(p, options)
    return p


def main(argv=None) -> int:
    """Entry point of ``python -m pipelines paper``: 0 on success, 2 on bad input (one line, also when a
    step fails on bad input); a step that fails on a bug keeps its traceback."""
    return run_command(_main, argv)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(logging.INFO)
    cfg = from_args(PaperConfig, args)
    for name, path in (("--shapenet", cfg.shapenet), ("--pix3d", cfg.pix3d)):
        if path is not None:
            check_folder(path, name)
    resolve_device(args.device)  # checked here, before any step runs
    steps = make_steps(cfg)
    check_steps(steps, args.only, args.start)
    if args.list:
        for s in steps:
            print(f"{s.name:22s} {s.help}")
        return 0
    if args.dry_run:
        out = check_writable(Path(cfg.out))
        plan = make_plan(cfg)
        print(format_plan(plan))
        out.mkdir(parents=True, exist_ok=True)
        atomic_json(out / "plan.json", dict(plan), indent=1, sort_keys=False, allow_nan=False)
        print(f"plan written to {out / 'plan.json'}")
        return 0
    resume = "python -m pipelines paper " + " ".join(shlex.quote(a) for a in argv if a != "--fresh")
    run_steps(steps, Path(cfg.out), resume, only=args.only, start=args.start, fresh=args.fresh, owned=PAPER_LAYOUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
