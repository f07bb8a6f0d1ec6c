"""``python -m recon <command> ...``: train, stage2, evaluate, predict.

Each command lives in its own module of :mod:`recon.commands` with a ``main(argv) -> int``.
"""

from __future__ import annotations

import sys
from functools import partial

from common.errors import dispatch

COMMANDS = {
    "train": ("recon.commands.train", "train the 2D-3D net (coord), MDCN or MTDCN"),
    "stage2": ("recon.commands.stage2", "write stage-2 shards from a good and a bad 2D-3D net"),
    "evaluate": ("recon.commands.evaluate", "per-category tables in the paper's layout"),
    "predict": ("recon.commands.predict", "one RGB image to a coloured point cloud"),
}


#: ``main(argv=None) -> int``: run ``<command> ...`` (see :func:`common.errors.dispatch`).
main = partial(dispatch, __package__, COMMANDS)


if __name__ == "__main__":
    sys.exit(main())
