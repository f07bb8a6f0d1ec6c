"""The data of the nets: the rows of a dataset folder (:mod:`~recon.data.index`), the PyTorch
datasets over them (:mod:`~recon.data.datasets`), the reader's fast paths
(:mod:`~recon.data.fastread`), the encodings of depth, RGB and texture (:mod:`~recon.data.encoding`)
and of the items (:mod:`~recon.data.items`), and the stage-2 folders the completion nets train on
(:mod:`~recon.data.stage2_build`)."""
