"""The method on the test models: the scoring of every model (:mod:`~recon.evaluation.scoring`:
:func:`~recon.evaluation.scoring.evaluate`) and its report, the paper's tables and the files
written (:mod:`~recon.evaluation.report`)."""
