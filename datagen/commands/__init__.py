"""The ``python -m datagen`` commands (see :mod:`datagen.__main__`): each module holds one command's
``build_parser()`` and ``main(argv=None, *, verbose=False) -> int`` (``render``, ``build``, ``verify``,
``inspect``, ``export``); :mod:`~datagen.commands.shared` holds what they share (the parser, the
resource caps options, the entry point)."""
