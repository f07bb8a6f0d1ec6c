"""``python -m pipelines demo|paper``: the end-to-end commands.

Each command lives in its own module of :mod:`pipelines.commands` with a ``main(argv) -> int``.
"""

from __future__ import annotations

import sys
from functools import partial

from common.errors import dispatch

COMMANDS = {
    "demo": ("pipelines.commands.demo", "the whole method on the built-in procedural shapes (the main job)"),
    "paper": ("pipelines.commands.paper", "the paper's protocol on ShapeNetCore (and Pix3D)"),
}


#: ``main(argv=None) -> int``: run ``<command> ...`` (see :func:`common.errors.dispatch`).
main = partial(dispatch, __package__, COMMANDS)


if __name__ == "__main__":
    sys.exit(main())
