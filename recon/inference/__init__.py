"""The trained method on input images: the reconstructor (:mod:`~recon.inference.reconstructor`:
image -> coordinates -> partial views -> completed views -> clouds) and one image file to a PLY
and its figure (:mod:`~recon.inference.image_to_cloud`)."""
