"""The ``python -m recon`` commands (see :mod:`recon.__main__`): each module holds one command's
parser and ``main(argv) -> int``, around a function of the parts library (:mod:`recon.training`,
:mod:`recon.stage2_data`, :mod:`recon.evaluation`, :mod:`recon.prediction`)."""
