"""What the inference commands (``stage2``, ``evaluate``, ``predict``) share: the options
declared the same way in several of them, the parser made from a command's options
dataclass and the entry point around a command's work."""

from __future__ import annotations

import logging
from typing import Callable

from common.errors import ArgumentParser, run_command, setup_logging
from common.options import add_options, option

from .geometry import MAX_U
from .infer import resolve_device



def device_option(default: str = "cpu"):
    """``--device``, read with :func:`recon.infer.resolve_device` (by :func:`run_cli`)."""
    return option(default, help="torch device: auto (cuda when available), cpu, cuda or cuda:N")


def u_option():
    """``--U``: the sub-pixel buffer size of the joint projection."""
    return option(5, help="sub-pixel buffer size of the joint projection", unit="sub-pixels per side",
                  range=(1, MAX_U))


def parser_of(options_cls, prog: str, doc: str) -> ArgumentParser:
    """The parser of a command whose options are the fields of ``options_cls`` (its
    description: the first paragraph of ``doc``)."""
    p = ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    add_options(p, options_cls)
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
