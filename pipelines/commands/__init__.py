"""The ``python -m pipelines`` commands (see :mod:`pipelines.__main__`): each module holds one command's
parser and ``main(argv) -> int``, around the pipeline it runs (:mod:`pipelines.demo`, :mod:`pipelines.paper`)."""
