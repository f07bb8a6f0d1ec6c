"""``python -m pipelines demo``: the whole method on the built-in procedural shapes.

The command line of :mod:`pipelines.demo` (its steps, each skipped when already done;
``--fresh`` starts over, ``--only STEP`` runs one, ``--from STEP`` starts there).
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path

from common.errors import ArgumentParser, run_command, setup_logging
from common.options import add_options, from_args, option
from common.progress import LOGGER as PROGRESS_LOGGER
from common.workers import backend_option, jobs_option

from ..demo import SIZES, make_steps
from ..steps import run_steps

#: What a demo folder holds besides ``state.json`` (``--fresh`` deletes a folder holding only these).
DEMO_LAYOUT = ("data", "runs", "stage2", "eval", "oracle", "predict", "report.md", "report_*.png")


def main(argv=None) -> int:
    """Entry point of ``python -m pipelines demo``: expected failures are one line, exit status 2."""
    return run_command(_main, argv)


@dataclass
class DemoOptions:
    """The options of ``python -m pipelines demo``."""

    out: str = option("runs/demo", help="output folder")
    fresh: bool = option(False, help="delete what an earlier run wrote into the output folder and start over "
                                     "(refused when the folder holds anything else)")
    size: str = option("demo", choices=sorted(SIZES), help="demo (the main job) or tiny (smoke test)")
    jobs: int = jobs_option(2, help="build and evaluation workers")
    backend: str = backend_option(help="how the build and evaluation workers run: joblib's loky or Dask")
    threads: int = option(0, range=(0, 1024), unit="threads",
                          help="torch CPU threads while training (0: torch's default; 1 helps on a busy machine)")
    only: str | None = option(None, metavar="STEP", default_text="every step", help="run only this step")
    start: str | None = option(None, flag="--from", metavar="STEP", default_text="the first step",
                               help="run from this step on")


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="python -m pipelines demo", description=__doc__.split("\n\n")[0])
    add_options(p, DemoOptions)
    return p


def _main(argv) -> int:
    o = from_args(DemoOptions, build_parser().parse_args(argv))
    setup_logging(logging.WARNING)
    # the long steps' progress lines (training, stage 2, evaluation), also into a log file
    logging.getLogger(PROGRESS_LOGGER).setLevel(logging.INFO)
    out = Path(o.out)
    size = SIZES[o.size]
    cmd = f"python -m pipelines demo --out {o.out} --size {o.size}"
    state = run_steps(make_steps(out, size, o.jobs, o.backend, o.threads), out, cmd, o.only, o.start,
                      fresh=o.fresh, owned=DEMO_LAYOUT)
    total = sum(s.get("seconds", 0) for s in state["steps"].values())
    print(f"demo done: {out / 'report.md'} ({total:.0f} s of steps, peak memory {state['peak_rss_mb']:.0f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
