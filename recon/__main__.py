"""``python -m recon <command> ...``: train, stage2, evaluate, predict.

Each command lives in its own module with a ``main(argv) -> int``.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "train": ("recon.train", "train the 2D-3D net (coord), MDCN or MTDCN"),
    "stage2": ("recon.stage2", "write stage-2 shards from a good and a bad 2D-3D net"),
    "evaluate": ("recon.evaluate", "per-category tables in the paper's layout"),
    "predict": ("recon.predict", "one RGB image to a coloured point cloud"),
}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        print("usage: python -m recon {" + ",".join(COMMANDS) + "} ...\n")
        for name, (_, help_) in COMMANDS.items():
            print(f"  {name:10s} {help_}")
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    module = importlib.import_module(COMMANDS[argv[0]][0])
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
