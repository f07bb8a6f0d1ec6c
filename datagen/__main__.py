"""``python -m datagen <command>``: render, build, verify, inspect, export."""

import sys

from datagen.commands.parser import main

if __name__ == "__main__":
    sys.exit(main())
