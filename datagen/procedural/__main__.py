"""``python -m datagen.procedural``: contact sheets and timings of the shape library."""

from .pictures import _main

raise SystemExit(_main())
