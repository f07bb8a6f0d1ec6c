"""The ``python -m recon`` commands (see :mod:`recon.__main__`): each module holds one command's
parser and ``main(argv) -> int``, around a function of the stages (:func:`recon.train.loop.train`,
:func:`recon.data.stage2_build.make_stage2`, :func:`recon.evaluation.scoring.evaluate`,
:func:`recon.inference.image_to_cloud.predict`); :mod:`~recon.commands.shared` holds what they
share (the parser made from the options dataclasses, the entry point)."""
