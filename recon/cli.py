"""What the inference commands (``stage2``, ``evaluate``, ``predict``) share: the
``--device`` option and the entry point around a command's work."""

from __future__ import annotations

import logging
from typing import Callable

from datagen.errors import ArgumentParser, run_command

from .infer import resolve_device

LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"


def add_device_option(parser: ArgumentParser, default: str = "cpu") -> None:
    """``--device``, read with :func:`recon.infer.resolve_device`."""
    parser.add_argument("--device", default=default,
                        help=f"torch device: auto (cuda when available), cpu, cuda or cuda:N (default {default})")


def run_cli(build_parser: Callable[[], ArgumentParser], work: Callable, argv=None) -> int:
    """Parse ``argv`` with ``build_parser()``, log at INFO (WARNING with ``--quiet``), turn
    ``--device`` into a checked torch device and return ``work(args)``; expected failures are
    one line and exit status 2 (:func:`datagen.errors.run_command`)."""

    def body(argv) -> int:
        args = build_parser().parse_args(argv)
        logging.basicConfig(level=logging.WARNING if getattr(args, "quiet", False) else logging.INFO,
                            format=LOG_FORMAT)
        if hasattr(args, "device"):
            args.device = resolve_device(args.device, "--device")
        return work(args)

    return run_command(body, argv)
