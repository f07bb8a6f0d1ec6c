"""The inspection tools of a dataset folder: ``samples`` (:func:`read_sample`, :func:`inspect`: a
summary table and a picture of one sample, :func:`sample_preview`) and ``export`` (one sample as
EXR / PNG / PLY / JSON: :func:`datagen.inspection.export.export`)."""

from __future__ import annotations

from .samples import inspect, read_sample, sample_preview

__all__ = ["inspect", "read_sample", "sample_preview"]
