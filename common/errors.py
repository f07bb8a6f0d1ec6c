"""Expected failures and how every command reports them.

Every command of the package (``python -m datagen ...``, ``python -m recon ...``,
``python -m pipelines ...``) runs through :func:`run_command`: an expected failure
(bad file, bad folder, bad option: an :class:`InputError`, one of the package's
error types derived from it or registered in :data:`EXPECTED`, or an ``OSError``
naming a path) becomes one line ``error: <culprit>: <problem>`` on stderr and
exit status 2, with no traceback; ``--debug`` anywhere on the command line shows
the traceback instead. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from typing import Callable, Sequence


class InputError(ValueError):
    """Bad input: ``InputError(culprit, problem)`` prints as ``"<culprit>: <problem>"``.

    ``culprit`` names the file, folder or option (``--res``) at fault.
    """

    def __init__(self, culprit, problem: str):
        self.culprit = str(culprit)
        self.problem = str(problem)
        super().__init__(f"{self.culprit}: {self.problem}")

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.culprit, self.problem))


#: Error types (besides InputError and OSError) that are expected failures; other modules
#: add theirs with :func:`expected`.
EXPECTED: list[type[BaseException]] = [InputError]


def expected(cls):
    """Class decorator: register an error type as an expected failure of every command."""
    if cls not in EXPECTED:
        EXPECTED.append(cls)
    return cls


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (an OSError names its file)."""
    if isinstance(exc, OSError) and getattr(exc, "filename", None) is not None:
        text = f"{exc.filename}: {exc.strerror or exc}"
    else:
        text = str(exc)
    text = " ".join(text.split())
    return text or type(exc).__name__


#: The one log line format of every command (datagen, recon, pipelines).
LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"


def setup_logging(level: int = logging.INFO) -> None:
    """The log set-up of every command: ``LOG_FORMAT`` on stderr at ``level``."""
    logging.basicConfig(level=level, format=LOG_FORMAT)


def run_command(fn: Callable[[list[str]], int | None], argv: Sequence[str] | None = None) -> int:
    """Run ``fn(argv)``; expected failures become one line and exit status 2 (see the module doc)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    try:
        return int(fn(argv) or 0)
    except KeyboardInterrupt:
        if debug:
            raise
        print("error: interrupted", file=sys.stderr)
        return 130
    except (OSError, *EXPECTED) as e:
        if debug:
            raise
        print(f"error: {one_line(e)}", file=sys.stderr)
        return 2


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose usage errors are :class:`InputError` (one line, exit 2
    through :func:`run_command`) naming the option: ``--res: must be in 1..4096, got 0``.

    ``unknown_culprit`` names the culprit of unrecognized arguments (default: ``prog``); the
    datagen commands name their package there (``python -m datagen: unrecognized arguments: ...``).
    """

    def __init__(self, *args, unknown_culprit: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.unknown_culprit = unknown_culprit

    def error(self, message: str):
        m = re.match(r"argument (\S+?)(?:/\S+)?: (.*)", message)
        if m:
            raise InputError(m.group(1), m.group(2))
        if self.unknown_culprit and message.startswith("unrecognized arguments:"):
            raise InputError(self.unknown_culprit, message)
        raise InputError(self.prog, message)


def int_in(lo: int | None = None, hi: int | None = None):
    """An argparse ``type``: an integer in ``lo..hi`` (either end may be open)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            span = f"{'' if lo is None else lo}..{'' if hi is None else hi}"
            raise argparse.ArgumentTypeError(f"must be in {span}, got {v}")
        return v

    parse.__name__ = "integer"
    return parse


def float_in(lo: float | None = None, hi: float | None = None, *, above: bool = False):
    """An argparse ``type``: a finite number in ``lo..hi`` (``above``: strictly greater than ``lo``)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        low = lo is not None and (v <= lo if above else v < lo)
        if v != v or v in (float("inf"), float("-inf")) or low or (hi is not None and v > hi):
            span = f"{'' if lo is None else ('> ' if above else '') + str(lo)}..{'' if hi is None else hi}"
            raise argparse.ArgumentTypeError(f"must be a finite number in {span}, got {text}")
        return v

    parse.__name__ = "number"
    return parse


#: A package option that may precede the command name: (its flags, the keyword of the command's
#: ``main`` it sets to True, its help), e.g. ``(("-v", "--verbose"), "verbose", "log debug messages")``.
PackageFlag = tuple[tuple[str, ...], str, str]


def dispatch(package: str, commands: dict[str, tuple[str, str]], argv: Sequence[str] | None = None,
             flags: Sequence[PackageFlag] = ()) -> int:
    """``python -m <package> [flags] <command> ...``: run ``commands[command][0]``'s ``main(rest)``.

    ``commands`` maps a command name to (module, one-line help); every such module holds the
    command's ``build_parser()`` (its whole command line) and ``main(argv=None) -> int``, which goes
    through :func:`run_command` itself. A package flag (``flags``) given before the command name
    becomes ``main(rest, keyword=True)``. An unknown or missing command is one line and exit
    status 2, ``-h`` prints the list.
    """
    import importlib

    argv = list(sys.argv[1:] if argv is None else argv)
    words = [a for a in argv if a != "--debug"]
    given = {}
    while words and any(words[0] in names for names, _, _ in flags):
        given.update((kw, True) for names, kw, _ in flags if words[0] in names)
        argv.remove(words.pop(0))
    name = words[0] if words else None
    usage = "\n".join([f"usage: python -m {package} " + "".join(f"[{names[0]}] " for names, _, _ in flags)
                       + "{" + ",".join(commands) + "} ... [--debug]", ""]
                      + [f"  {n:10s} {h}" for n, (_, h) in commands.items()]
                      + [""] * bool(flags) + [f"  {', '.join(names)}  {h}" for names, _, h in flags])
    if name in commands:
        rest = list(argv)
        rest.remove(name)
        return int(importlib.import_module(commands[name][0]).main(rest, **given) or 0)
    if name in ("-h", "--help"):
        print(usage)
        return 0

    def refuse(_):
        print(usage, file=sys.stderr)
        what = "no command given" if name is None else f"unknown command {name!r}"
        raise InputError("command", f"{what} (one of {', '.join(commands)})")

    return run_command(refuse, [])
