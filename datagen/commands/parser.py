"""``python -m datagen render|build|verify|inspect|export``.

Every command runs through :func:`common.errors.run_command`: a bad option, file
or folder is one line ``error: <culprit>: <problem>`` and exit status 2 (``--debug``
shows the traceback). Options and paths are checked before any work starts.
"""

from __future__ import annotations

import importlib
import logging

from common import limits
from common.errors import ArgumentParser, run_command, setup_logging
from common.options import add_options, from_args
from datagen.settings import CapsOptions

#: the commands in the order of the help: name -> (its module of :mod:`datagen.commands`, whether
#: it takes the resource caps). Each module holds ``HELP``, ``add_arguments(parser)`` and ``run(args)``.
COMMANDS = {
    "render": ("render", True),
    "build": ("build", True),
    "verify": ("verify", False),
    "inspect": ("inspect", False),
    "export": ("export", False),
}


def main(argv=None) -> int:
    return run_command(_main, argv)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(logging.DEBUG if args.verbose else logging.INFO)
    if hasattr(args, "max_faces"):
        raise_caps(args)
    return int(args.func(args) or 0)


def add_caps(parser) -> None:
    """The resource caps options (:class:`datagen.settings.CapsOptions`) in their own group."""
    add_options(parser.add_argument_group("resource caps"), CapsOptions)


def raise_caps(args) -> None:
    """Raise the resource caps of this process to those given (:func:`common.limits.raise_caps`)."""
    caps = from_args(CapsOptions, args)
    limits.raise_caps(faces=caps.max_faces, image_pixels=caps.max_texture_pixels, mesh_bytes=caps.max_mesh_bytes)


def build_parser() -> ArgumentParser:
    """The ``python -m datagen`` command line, from the declarations of :mod:`datagen.settings` (no
    numba or Mitsuba import)."""
    p = ArgumentParser(prog="python -m datagen", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages (default: off)")
    sub = p.add_subparsers(dest="command", required=True)
    for name, (module, caps) in COMMANDS.items():
        command = importlib.import_module(f"{__package__}.{module}")
        c = sub.add_parser(name, help=command.HELP)
        command.add_arguments(c)
        if caps:
            add_caps(c)
        c.set_defaults(func=command.run)
    return p
