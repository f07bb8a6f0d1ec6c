"""DistributedDataParallel training (``torchrun``, ``WORLD_SIZE > 1``): the process context
(:class:`Dist`: rank, device, the all-reduces a run needs), batch norm over the global batch
(:class:`GlobalBatchNorm2d`, :func:`sync_batch_norm`) and each rank's RNG states in a checkpoint
(:func:`rank_rng`)."""

from __future__ import annotations

import logging
import os

import torch
from torch import nn

from recon.device import resolve_device
from recon.train.losses import clamped_count

log = logging.getLogger(__name__)


class Dist:
    """The distributed context (single process when WORLD_SIZE <= 1)."""

    def __init__(self, device_opt: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        named = resolve_device(device_opt, "--device")
        want_cuda = named.type == "cuda"
        if want_cuda:  # under torchrun each rank takes the GPU of its local rank
            index = self.local_rank if self.world > 1 else \
                (torch.cuda.current_device() if named.index is None else named.index)
            self.device = torch.device("cuda", index)
            torch.cuda.set_device(self.device)
        else:
            self.device = torch.device("cpu")
        self.initialised_here = False
        if self.world > 1:
            import torch.distributed as dist

            if not dist.is_initialized():
                dist.init_process_group(backend="nccl" if want_cuda else "gloo")
                self.initialised_here = True

    @property
    def main(self) -> bool:
        return self.rank == 0

    def all_sum(self, values: list[float]) -> list[float]:
        if self.world == 1:
            return values
        import torch.distributed as dist

        t = torch.tensor(values, dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        return t.tolist()

    def count_share(self, count: torch.Tensor) -> torch.Tensor:
        """This rank's share of a count summed over all ranks (at least 1 in all): the divisor
        that makes the mean of the ranks' losses the loss of the global batch."""
        if self.world == 1:
            return clamped_count(count)
        import torch.distributed as dist

        total = count.detach().to(torch.float64).clone()
        dist.all_reduce(total)
        return (total.clamp_min(1.0) / self.world).to(count.dtype if count.is_floating_point() else torch.float32)

    def gather_objects(self, obj) -> list:
        """``obj`` of every rank, in rank order."""
        if self.world == 1:
            return [obj]
        import torch.distributed as dist

        out = [None] * self.world
        dist.all_gather_object(out, obj)
        return out

    def barrier(self) -> None:
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()

    def close(self) -> None:
        if self.initialised_here:
            import gc

            import torch.distributed as dist

            gc.collect()  # free the DDP wrapper (reference cycles) before its process group goes
            dist.destroy_process_group()


class GlobalBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics are those of the batch of all ranks (a
    ``SyncBatchNorm`` for any device and backend, gloo included): the per-channel sums are
    all-reduced with autograd (``torch.distributed.nn.functional.all_reduce``), so the
    gradients are those of the global batch too. Same parameters and buffers as BatchNorm2d."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        import torch.distributed as dist

        if not self.training or not dist.is_initialized() or dist.get_world_size() == 1:
            return super().forward(x)
        from torch.distributed.nn.functional import all_reduce

        c = x.shape[1]
        count = all_reduce(torch.tensor([x.numel() / c], dtype=x.dtype, device=x.device))
        mean = all_reduce(x.sum(dim=(0, 2, 3))) / count
        centred = x - mean[None, :, None, None]
        var = all_reduce((centred * centred).sum(dim=(0, 2, 3))) / count  # biased, as BatchNorm normalises
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked += 1
                f = 1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum
                unbiased = var * (count / (count - 1).clamp_min(1.0))
                self.running_mean.mul_(1 - f).add_(mean.detach(), alpha=f)
                self.running_var.mul_(1 - f).add_(unbiased.detach(), alpha=f)
        y = centred * torch.rsqrt(var + self.eps)[None, :, None, None]
        if self.affine:
            y = y * self.weight[None, :, None, None] + self.bias[None, :, None, None]
        return y


def sync_batch_norm(model: nn.Module, device: torch.device) -> nn.Module:
    """Make ``model``'s BatchNorm2d layers use the global batch's statistics under DDP
    (in place, keeping the parameter and buffer objects, so an optimizer built before stays
    valid): ``nn.SyncBatchNorm`` on CUDA, :class:`GlobalBatchNorm2d` elsewhere."""
    if device.type == "cuda":
        return nn.SyncBatchNorm.convert_sync_batchnorm(model)
    for parent in model.modules():
        for name, child in list(parent.named_children()):
            if type(child) is nn.BatchNorm2d:
                new = GlobalBatchNorm2d(child.num_features, child.eps, child.momentum, child.affine,
                                        child.track_running_stats)
                for key, value in list(child._parameters.items()) + list(child._buffers.items()):
                    setattr(new, key, value)
                new.train(child.training)
                setattr(parent, name, new)
    return model


def rank_rng(tensors: dict, meta: dict, rank: int) -> tuple[dict, dict]:
    """The RNG states of ``rank`` in a training checkpoint (rank 0's when it holds no others:
    a checkpoint of a single-process run, or of an earlier version)."""
    ranks = meta.get("rng_ranks") or []
    if rank == 0 or rank > len(ranks):
        if rank:
            log.warning("the checkpoint holds no RNG states of rank %d: it continues rank 0's stream", rank)
        return tensors, meta["rng"]
    prefix = f"rank{rank}."
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}, ranks[rank - 1]
