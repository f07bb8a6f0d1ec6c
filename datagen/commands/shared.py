"""What the ``python -m datagen`` commands share: the parser of a command (:func:`command_parser`),
the resource caps options (:func:`add_caps`, :func:`raise_caps`) and the entry point around a
command's work (:func:`run_cli`: logging, the caps raised, expected failures as one line).

Every command runs through :func:`common.errors.run_command`: a bad option, file or folder is one
line ``error: <culprit>: <problem>`` and exit status 2 (``--debug`` shows the traceback). Options
and paths are checked before any work starts.
"""

from __future__ import annotations

import logging
from typing import Callable

from common import limits
from common.errors import ArgumentParser, run_command, setup_logging
from common.options import add_options, from_args
from datagen.settings import CapsOptions

#: the package, as the culprit of unrecognized arguments (``python -m datagen: unrecognized arguments: ...``)
PROG = "python -m datagen"


def command_parser(name: str) -> ArgumentParser:
    """The empty parser of ``python -m datagen <name>`` (no description: the help starts at the usage)."""
    return ArgumentParser(prog=f"{PROG} {name}", unknown_culprit=PROG)


def add_caps(parser) -> None:
    """The resource caps options (:class:`datagen.settings.CapsOptions`) in their own group."""
    add_options(parser.add_argument_group("resource caps"), CapsOptions)


def raise_caps(args) -> None:
    """Raise the resource caps of this process to those given (:func:`common.limits.raise_caps`)."""
    caps = from_args(CapsOptions, args)
    limits.raise_caps(faces=caps.max_faces, image_pixels=caps.max_texture_pixels, mesh_bytes=caps.max_mesh_bytes)


def run_cli(build_parser: Callable[[], ArgumentParser], work: Callable, argv=None, verbose: bool = False) -> int:
    """Parse ``argv`` with ``build_parser()``, log at INFO (DEBUG with ``verbose``: ``python -m datagen
    -v <command>``), raise the resource caps when the command takes them and return ``work(args)``;
    expected failures are one line and exit status 2 (:func:`common.errors.run_command`)."""

    def body(argv) -> int:
        args = build_parser().parse_args(argv)
        setup_logging(logging.DEBUG if verbose else logging.INFO)
        if hasattr(args, "max_faces"):
            raise_caps(args)
        return int(work(args) or 0)

    return run_command(body, argv)


def entry_points(name: str, options: tuple, run: Callable, caps: bool = False, groups: tuple = ()):
    """``(build_parser, main)`` of the command ``python -m datagen <name>``: its parser holds the
    options of each dataclass of ``options``, then each ``(title, dataclasses)`` of ``groups`` as an
    argument group, then the resource caps when ``caps``; ``main(argv=None, *, verbose=False)``
    parses, runs ``run(args)`` and makes expected failures one line, exit status 2 (:func:`run_cli`)."""

    def build_parser() -> ArgumentParser:
        p = command_parser(name)
        for cls in options:
            add_options(p, cls)
        for title, classes in groups:
            group = p.add_argument_group(title)
            for cls in classes:
                add_options(group, cls)
        if caps:
            add_caps(p)
        return p

    def main(argv=None, *, verbose: bool = False) -> int:
        return run_cli(build_parser, run, argv, verbose)

    main.__doc__ = f"Entry point of ``{PROG} {name}``: expected failures are one line, exit status 2."
    return build_parser, main
