"""``python -m pipelines demo|paper``: the end-to-end commands."""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "demo": ("pipelines.demo", "the whole method on the built-in procedural shapes (the main job)"),
    "paper": ("pipelines.paper", "the paper's protocol on ShapeNetCore (and Pix3D)"),
}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        print("usage: python -m pipelines {" + ",".join(COMMANDS) + "} ...\n")
        for name, (_, help_) in COMMANDS.items():
            print(f"  {name:8s} {help_}")
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    module = importlib.import_module(COMMANDS[argv[0]][0])
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
