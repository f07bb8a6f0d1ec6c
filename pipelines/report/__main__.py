"""``python -m pipelines.report OUT``: (re)write OUT/report.md and list its problems."""

from __future__ import annotations

import sys

from common.errors import ArgumentParser, run_command

from . import check_report, write_report


def main(argv=None) -> int:
    """Entry point of ``python -m pipelines.report``: 0 when the report has no problems, else 1."""
    return run_command(_main, argv)


def _main(argv) -> int:
    p = ArgumentParser(prog="python -m pipelines.report", description=write_report.__doc__.split("\n")[0])
    p.add_argument("out", help="pipeline output folder")
    args = p.parse_args(argv)
    path = write_report(args.out)
    print(f"report: {path}")
    problems = check_report(args.out)
    for q in problems:
        print(f"  problem: {q}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
