"""What the commands share: the parser made from a command's options dataclasses
(:func:`parser_of`) and the entry point around a command's work (:func:`run_cli`: logging,
``--device`` resolved by :func:`recon.device.resolve_device`, expected failures as one line)."""

from __future__ import annotations

import logging
from typing import Callable

from common.errors import ArgumentParser, run_command, setup_logging
from common.options import add_options

from recon.device import resolve_device


def parser_of(options_classes, prog: str, doc: str) -> ArgumentParser:
    """The parser of a command whose options are the fields of the dataclasses
    ``options_classes``, in their order (its description: the first paragraph of ``doc``)."""
    p = ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    for cls in options_classes:
        add_options(p, cls)
    return p


def run_cli(build_parser: Callable[[], ArgumentParser], work: Callable, argv=None,
            quiet: Callable = lambda args: getattr(args, "quiet", False)) -> int:
    """Parse ``argv`` with ``build_parser()``, log at INFO (WARNING when ``quiet(args)``: by default
    with ``--quiet``), turn ``--device`` into a checked torch device and return ``work(args)``;
    expected failures are one line and exit status 2 (:func:`common.errors.run_command`)."""

    def body(argv) -> int:
        args = build_parser().parse_args(argv)
        setup_logging(logging.WARNING if quiet(args) else logging.INFO)
        if hasattr(args, "device"):
            args.device = resolve_device(args.device, "--device")
        return work(args)

    return run_command(body, argv)
