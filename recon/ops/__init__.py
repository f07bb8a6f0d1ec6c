"""The operations of the method on tensors and clouds: torch camera geometry and the joint
projection (:mod:`~recon.ops.geometry`), joint fusion and its filters (:mod:`~recon.ops.fusion`),
and the metrics (:mod:`~recon.ops.metrics`)."""
