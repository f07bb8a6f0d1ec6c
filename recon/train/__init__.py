"""Training of the 2D-3D net, MDCN and MTDCN: the settings and presets (:mod:`~recon.train.config`),
the schedule and seeds (:mod:`~recon.train.schedule`), the losses (:mod:`~recon.train.losses`),
DistributedDataParallel (:mod:`~recon.train.distributed`), run folders (:mod:`~recon.train.runs`),
the loop (:mod:`~recon.train.loop`: :func:`~recon.train.loop.train`) and checkpoints
(:mod:`~recon.train.checkpoint`)."""
