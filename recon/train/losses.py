"""The losses of the three nets: :func:`loss_fn` (the training loss of a batch) and
:func:`evaluate` (the mean loss of a loader, the run's test loss), with the batch's way to the
device (:func:`to_device`: encoded there when its dataset gives items as stored)."""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.data import DataLoader

from recon.data.encoding import VALID_THRESHOLD


def clamped_count(count: torch.Tensor) -> torch.Tensor:
    return count.clamp_min(1.0)


def loss_fn(kind: str, pred: torch.Tensor, batch: dict, coord_loss: str = "masked",
            background_weight: float = 0.1, norm=clamped_count) -> torch.Tensor:
    """Training loss (a scalar).

    coord: ``pred`` and ``batch["coord"]`` (B, 3, H, W) raw xyz, ``batch["mask"]``
    (B, H, W) bool; ``masked``: mean |error| over object pixels plus
    ``background_weight`` x mean |error| over the others; ``plain``: mean |error|.
    mdcn / mtdcn: mean |pred - batch["target"]| over all pixels (encoded values);
    with a mask head (``pred`` has one channel more than the target): mean |error|
    of the value channels over the target's object pixels plus mean |error| of the
    mask channel against +1 (object) / -1 (empty) over all pixels.

    ``norm`` maps a pixel count of the batch to the divisor of its mean (default: the
    count, at least 1). Under DDP it is this rank's share of the global batch's count
    (:meth:`recon.train.distributed.Dist.count_share`), so that the gradients DDP averages are those of the
    global batch's loss.
    """
    if kind == "coord":
        err = (pred - batch["coord"]).abs()
        if coord_loss == "plain":
            return err.mean()
        m = batch["mask"].unsqueeze(1).expand_as(err).to(err.dtype)
        obj = (err * m).sum() / norm(m.sum())
        bg = (err * (1 - m)).sum() / norm((1 - m).sum())
        return obj + background_weight * bg
    target = batch["target"]
    if pred.shape[2] == target.shape[2] + 1:
        obj = (target[:, :, -1:] > VALID_THRESHOLD).to(pred.dtype)       # depth is the last target channel
        value = ((pred[:, :, :-1] - target).abs() * obj).sum() / norm(obj.sum() * target.shape[2])
        mask = (pred[:, :, -1:] - (2 * obj - 1)).abs().mean()
        return value + mask
    if pred.shape != target.shape:
        raise ValueError(f"loss_fn: {kind} prediction {tuple(pred.shape)} does not fit target {tuple(target.shape)}")
    return (pred - target).abs().mean()


def net_input(kind: str, batch: dict) -> torch.Tensor:
    """The network input of a batch: ``rgb`` for coord, ``input`` otherwise."""
    return batch["rgb"] if kind == "coord" else batch["input"]


def to_device(kind: str, batch: dict, device: torch.device, encoded: bool = True) -> dict:
    """``batch`` moved to ``device``, and encoded there when its dataset's items are as stored
    (``encoded=False``, :func:`recon.data.items.encode_batch`)."""
    batch = {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
    if encoded:
        return batch
    from recon.data.items import encode_batch

    return encode_batch(kind, batch)


def gives_encoded(ds) -> bool:
    """Whether ``ds`` gives encoded items (every dataset but ours made with ``encoded=False``)."""
    return getattr(ds, "encoded", True)


@torch.no_grad()
def evaluate(kind: str, model: nn.Module, loader: DataLoader, config: TrainConfig,
             device: torch.device, dist: Dist | None = None) -> dict:
    """Mean loss per item over ``loader`` (and, for coord, the masked L1: mean
    |error| over object pixels and channels), in eval mode."""
    was_training = model.training
    model.eval()
    tot_loss = tot_items = err_sum = err_cnt = 0.0
    for batch in loader:
        batch = to_device(kind, batch, device, gives_encoded(loader.dataset))
        pred = model(net_input(kind, batch)).float()
        n = pred.shape[0]
        tot_loss += float(loss_fn(kind, pred, batch, config.coord_loss, config.background_weight)) * n
        tot_items += n
        if kind == "coord":
            m = batch["mask"].unsqueeze(1).expand_as(pred)
            err_sum += float((pred - batch["coord"]).abs()[m].sum())
            err_cnt += float(m.sum())
    if dist is not None:
        tot_loss, tot_items, err_sum, err_cnt = dist.all_sum([tot_loss, tot_items, err_sum, err_cnt])
    model.train(was_training)
    out = {"test_loss": tot_loss / max(tot_items, 1.0)}
    if kind == "coord":
        out["test_masked_l1"] = err_sum / max(err_cnt, 1.0)
    return out
