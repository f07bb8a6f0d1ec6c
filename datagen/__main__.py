"""``python -m datagen [-v] <command> ...``: render, build, verify, inspect, export.

Each command lives in its own module of :mod:`datagen.commands` with a ``build_parser()`` and a
``main(argv=None, *, verbose=False) -> int``; ``-v`` before the command logs debug messages.
"""

from __future__ import annotations

import sys
from functools import partial

from common.errors import dispatch

COMMANDS = {
    "render": ("datagen.commands.render", "render one model into a one-model dataset folder"),
    "build": ("datagen.commands.build", "build a dataset of the catalogue (data_manifest.yaml); rerun to resume"),
    "verify": ("datagen.commands.verify", "check checksums, schema, counts, values; non-zero exit on any problem"),
    "inspect": ("datagen.commands.inspect", "summary table and a picture of one sample"),
    "export": ("datagen.commands.export", "one sample as EXR / PNG / PLY / JSON"),
}

#: the package option before the command name: ``python -m datagen -v build ...``
FLAGS = ((("-v", "--verbose"), "verbose", "log debug messages (default: off)"),)


#: ``main(argv=None) -> int``: run ``[-v] <command> ...`` (see :func:`common.errors.dispatch`).
main = partial(dispatch, __package__, COMMANDS, flags=FLAGS)


if __name__ == "__main__":
    sys.exit(main())
