"""The schedule of a run: the learning-rate factor of an epoch (:func:`lr_factor`), the seeds
(:func:`seed_everything`, :func:`mix_seed`) and the item order of an epoch (:class:`EpochSampler`)."""

from __future__ import annotations

import hashlib
import math
import random

import numpy as np
import torch
from torch.utils.data import Sampler


def lr_factor(epoch: int, epochs: int, decay_epochs: int) -> float:
    """Learning-rate multiplier of (0-based) ``epoch``: 1, then linear towards 0
    over the last ``decay_epochs`` epochs (pix2pix's rule: the last epoch gets
    ``1 / (decay_epochs + 1)``)."""
    return min(1.0, (epochs - epoch) / (decay_epochs + 1))


def mix_seed(*ints: int) -> int:
    """A 63-bit seed from a tuple of ints (stable across runs and machines)."""
    h = hashlib.sha256(",".join(str(int(i)) for i in ints).encode()).digest()
    return int.from_bytes(h[:8], "little") & ((1 << 63) - 1)


def seed_everything(seed: int) -> None:
    """Seed torch (CPU and CUDA), numpy and Python's ``random``."""
    torch.manual_seed(seed)
    np.random.seed(seed % (1 << 32))
    random.seed(seed)


class EpochSampler(Sampler[int]):
    """Item order of one epoch: a permutation drawn from a generator seeded with
    ``(seed, epoch)`` (or the identity when ``shuffle`` is off), padded to a
    multiple of ``world`` by repeating its head and split round-robin across
    ranks like ``DistributedSampler``; ``start`` items of this rank's share are
    skipped (mid-epoch resume)."""

    def __init__(self, n: int, seed: int, shuffle: bool = True, rank: int = 0, world: int = 1):
        if n < 1:
            raise ValueError("EpochSampler: the dataset is empty")
        self.n, self.seed, self.shuffle, self.rank, self.world = n, seed, shuffle, rank, world
        self.epoch, self.start = 0, 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        self.epoch, self.start = epoch, start

    def order(self) -> list[int]:
        """This rank's full item order for the current epoch."""
        if self.shuffle:
            g = torch.Generator().manual_seed(mix_seed(self.seed, self.epoch))
            perm = torch.randperm(self.n, generator=g).tolist()
        else:
            perm = list(range(self.n))
        total = math.ceil(self.n / self.world) * self.world
        perm = (perm * math.ceil(total / self.n))[:total]
        return perm[self.rank::self.world]

    def __iter__(self):
        return iter(self.order()[self.start:])

    def __len__(self) -> int:
        return math.ceil(self.n / self.world) - self.start
