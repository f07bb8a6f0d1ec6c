"""How maps are encoded as network inputs and outputs (one place for all nets).

Depth (camera z, 0 = empty): objects of the normalised frame lie within
radius 0.5 of the origin and cameras sit at distance 2, so z is in [1.5, 2.5].
It is encoded as ``(z - DEPTH_OFFSET) / DEPTH_SCALE`` (about [0.08, 0.92]) and
empty pixels as ``BACKGROUND`` (-1); a decoded pixel is valid where the
encoding exceeds ``VALID_THRESHOLD`` and the depth lies in ``[DEPTH_MIN, DEPTH_MAX]``
(the depths a normalised object can have, with a small margin): network outputs
blend object and background at silhouettes, and such blends decode to depths
in front of any possible surface.

A completion net with a mask head (``build_net(..., mask_head=True)``) has one
more output channel, last: > 0 where the pixel is object. Its depth channel is
trained on object pixels only, so :func:`decode_with_mask` takes validity from
the mask channel and depth from the depth channel.

RGB and texture (uint8): ``x / 127.5 - 1`` in [-1, 1]; empty texture pixels
are -1 (black). Object coordinates are raw object-frame xyz (about
[-0.5, 0.5]), 0 where empty.
"""

from __future__ import annotations

import torch

DEPTH_OFFSET = 1.4
DEPTH_SCALE = 1.2
BACKGROUND = -1.0
VALID_THRESHOLD = -0.5
#: camera distance 2 minus / plus the half-diagonal 0.5 of the normalised box, with a 0.02 margin
DEPTH_MIN = 1.48
DEPTH_MAX = 2.52


def encode_depth(z: torch.Tensor) -> torch.Tensor:
    """Camera z (any shape, 0 = empty) to the network encoding."""
    return torch.where(z > 0, (z - DEPTH_OFFSET) / DEPTH_SCALE, torch.full_like(z, BACKGROUND))


def _decode(e: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Camera z of the encoding ``e`` where ``valid`` and the depth is possible, else 0."""
    z = e * DEPTH_SCALE + DEPTH_OFFSET
    valid = valid & (z >= DEPTH_MIN) & (z <= DEPTH_MAX)
    return torch.where(valid, z, torch.zeros_like(e))


def decode_depth(e: torch.Tensor) -> torch.Tensor:
    """Network encoding back to camera z, 0 where the encoding says empty or the depth is impossible."""
    return _decode(e, e > VALID_THRESHOLD)


def decode_with_mask(e: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """Depth encoding ``e`` and mask channel ``m`` of a mask-head net to camera z
    (0 where ``m <= 0`` or the depth is impossible)."""
    return _decode(e, m > 0)


def encode_rgb(x: torch.Tensor) -> torch.Tensor:
    """uint8 (or 0..255 float) colours to [-1, 1] float32."""
    return x.float() / 127.5 - 1.0


def decode_rgb(e: torch.Tensor) -> torch.Tensor:
    """[-1, 1] back to uint8."""
    return ((e.clamp(-1, 1) + 1.0) * 127.5).round().to(torch.uint8)
