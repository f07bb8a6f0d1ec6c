"""The ``python -m datagen`` commands: ``parser`` (the command line, ``main``, the options the
commands share) and one module per command (``render``, ``build``, ``verify``, ``inspect``,
``export``), each with its ``HELP``, ``add_arguments(parser)`` and ``run(args)``."""
