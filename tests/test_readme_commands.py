"""Every command README.md shows is one today's parsers accept: each ``python -m datagen|recon|
pipelines ...`` line of its command blocks (``torchrun ... -m recon ...`` too) parsed by the
command's own parser, so that an option renamed, removed or narrowed fails here first. (Every such
line also runs, on tiny inputs, in ``test_readme_run.py``; the shard-reading code examples run in
``test_readme_examples.py``.)"""

from __future__ import annotations

import importlib
import re
import shlex
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
_COMMAND = re.compile(r"(?:python|torchrun)\S*\s.*?-m (datagen|recon|pipelines)\s+(.*)")


def readme_commands() -> list[tuple[str, str, list[str]]]:
    """(line, package, argv after ``-m PACKAGE``) of each command line of README's indented
    blocks, continuation lines joined and trailing comments dropped."""
    out, pending = [], ""
    for raw in README.read_text(encoding="utf-8").splitlines():
        if not raw.startswith("    "):
            pending = ""
            continue
        line = (pending + " " + raw.strip()).strip()
        if line.endswith("\\"):
            pending = line[:-1].strip()
            continue
        pending = ""
        line = re.split(r"\s{2,}#", line)[0].strip()
        for part in line.split("&&"):
            m = _COMMAND.search(part)
            if m:
                out.append((part.strip(), m.group(1), shlex.split(m.group(2))))
    return out


def _parser(package: str, argv: list[str]):
    """The parser of the command ``argv[0]`` of ``package`` (its module in the package's command
    table) and the words it parses; a package flag before the command (``datagen -v``) is dropped."""
    table = importlib.import_module(f"{package}.__main__")
    flags = {f for names, _, _ in getattr(table, "FLAGS", ()) for f in names}
    while argv and argv[0] in flags:
        argv = argv[1:]
    return importlib.import_module(table.COMMANDS[argv[0]][0]).build_parser(), argv[1:]


def test_readme_shows_every_package_s_commands():
    seen = {(pkg, argv[0]) for _, pkg, argv in readme_commands()}
    for pkg, cmd in [(p, c) for p in ("datagen", "recon", "pipelines")
                     for c in importlib.import_module(f"{p}.__main__").COMMANDS]:
        assert (pkg, cmd) in seen, f"README shows no 'python -m {pkg} {cmd}' command"


@pytest.mark.parametrize("line,package,argv", readme_commands(), ids=lambda x: x if isinstance(x, str) else None)
def test_readme_command_parses(line, package, argv):
    parser, rest = _parser(package, argv)
    parser.parse_args(rest)  # a refused option raises (one line, as the commands print it)
