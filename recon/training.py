"""Training of the 2D-3D net, MDCN and MTDCN (:func:`train`; the command line:
``python -m recon train coord|mdcn|mtdcn``, :mod:`recon.commands.train`).

A run folder holds:

* ``config.json``: the resolved :class:`TrainConfig`, the net kind and size,
  the data folder and the sha256 of its ``manifest.yaml``;
* ``loss.csv``: one row per epoch (``scope=epoch``: mean train loss, and as
  ``test_loss`` the loss on ``--eval-split`` (``test``, or ``val``) when the data
  has it) and, with ``--log-every N``, one row every N
  steps (``scope=step``: mean train loss since the previous row);
* ``checkpoints/last.ckpt``: everything needed to resume (weights, Adam state,
  scheduler, RNG states, position in the epoch), written at every epoch end
  and every ``--save-every`` steps;
* ``model.ckpt`` at the end: the weights and the meta that rebuild the net
  (:func:`load_run`).

Rerunning the same command resumes from ``last.ckpt`` and ends with the same
weights, bit for bit, as an uninterrupted run on the same machine: the order
of the training items in epoch ``e`` is a permutation drawn from a generator
seeded with ``(seed, e)``, the global RNGs are reseeded from ``(seed, e, rank)``
at the start of every epoch, and a mid-epoch checkpoint stores the RNG states
and the number of batches done.

Launched through ``torchrun`` (``WORLD_SIZE > 1``) it runs DistributedDataParallel:
each rank takes every ``WORLD_SIZE``-th item of the epoch's permutation (as
``DistributedSampler`` does), ``--batch-size`` is the global batch, rank 0
writes all files. It computes what one process does with the same global batch:
batch norm uses the statistics of the global batch (``nn.SyncBatchNorm`` on CUDA,
:class:`GlobalBatchNorm2d` on CPU), and the masked losses divide by the object
pixel count of the global batch (:func:`loss_fn` ``norm``); only dropout differs
(each rank draws its own masks). A checkpoint stores every rank's RNG states, so a
DDP run resumed mid-epoch ends as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import logging
import math
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, Sampler, default_collate

from common.errors import InputError
from common.files import atomic_json, atomic_path, check_folder, folder_lock, remove_temporaries
from common.options import flag_of, marked, option
from recon import checkpoint as ck
from recon.encoding import VALID_THRESHOLD
from recon.nets import NET_KINDS, NET_SIZES, build_net, check_size
from common.progress import ProgressLog, check_every, on_terminal, progress_option

log = logging.getLogger(__name__)

KINDS = tuple(NET_KINDS)

#: per preset: schedule and per-kind (lr, batch size)
PRESETS: dict[str, dict] = {
    # the paper's supplementary material; batch sizes are global (4 GPUs in the paper)
    "paper": {"epochs": 200, "decay_epochs": 100,
              "lr": {"coord": 0.0009, "mdcn": 0.0012, "mtdcn": 0.0008},
              "batch_size": {"coord": 64, "mdcn": 128, "mtdcn": 48}},
    # small nets for a few minutes on 2 CPU cores (batch of mdcn/mtdcn = sets of 8 views)
    "cpu-small": {"epochs": 20, "decay_epochs": 10,
                  "lr": {"coord": 2e-3, "mdcn": 2e-3, "mtdcn": 2e-3},
                  "batch_size": {"coord": 16, "mdcn": 4, "mtdcn": 4}},
}

#: meta of a ``last.ckpt`` that a resumed run reads
_STATE_KEYS = ("kind", "config", "epoch", "batch", "step", "elapsed", "accum", "loss_rows", "optimizer",
               "scheduler", "rng")

_CSV_FIELDS = ["scope", "epoch", "step", "lr", "train_loss", "test_loss", "test_masked_l1", "seconds"]


#: the ``marks`` of the settings a run and its resumption must agree on
_RESUME = ("resume_check",)
#: ranges of the numeric options
_COUNT = (1, 10**6)
_EVERY = (0, 10**9)


@dataclass
class TrainConfig:
    """Training settings, each also an option of ``python -m recon train`` (``--batch-size`` for
    ``batch_size``; see :mod:`common.options`); ``None`` fields are filled from the preset by
    :func:`resolve_config`. The fields marked ``resume_check`` must agree between a run and its resumption."""

    preset: str = option("cpu-small", choices=sorted(PRESETS), marks=_RESUME,
                         help="net size and schedule: paper (the paper's nets and schedule) or cpu-small "
                              "(small nets, short schedule)")
    net_size: dict | None = option(None, cli=False, marks=_RESUME,
                                   help="build_net size arguments (n_down, base, max_channels, dropout_inner); "
                                        "None: the preset's, with n_down fitted to the data resolution for "
                                        "cpu-small (the command line sets n_down and base)")
    epochs: int | None = option(None, range=_COUNT, unit="epochs", default_text="the preset's", marks=_RESUME,
                                help="length of the schedule")
    decay_epochs: int | None = option(None, range=(0, 10**6), unit="epochs", marks=_RESUME,
                                      default_text="the preset's share of --epochs, half in both presets",
                                      help="the learning rate decays linearly towards zero over the last N epochs")
    lr: float | None = option(None, range=(0, 10), above=True, default_text="the preset's", marks=_RESUME,
                              help="initial Adam learning rate")
    batch_size: int | None = option(None, range=(1, 4096), unit="items", default_text="the preset's",
                                    marks=_RESUME,
                                    help="global batch size (items: images for coord, 8-view sets for mdcn/mtdcn)")
    betas: tuple[float, float] = option((0.5, 0.999), cli=False, marks=_RESUME, help="Adam betas (the paper's)")
    views: str = option("all", choices=("all", "one"), marks=_RESUME,
                        help="coord: all input views of each object are items, or one (the first) per object")
    seed: int = option(0, range=(0, 2**63 - 1), marks=_RESUME,
                       help="seeds weights, shuffling, dropout and the datasets")
    device: str = option("auto", choices=("auto", "cpu", "cuda"), help="auto (CUDA when available), cpu or cuda")
    amp: bool = option(False, marks=_RESUME, help="mixed precision with torch.autocast on CUDA (ignored on CPU)")
    amp_dtype: str = option("bfloat16", choices=("bfloat16", "float16"), marks=_RESUME,
                            help="autocast dtype (float16 with a GradScaler)")
    workers: int = option(0, range=(0, 256), unit="processes", help="DataLoader worker processes")
    threads: int = option(0, range=(0, 1024), unit="threads",
                          help="torch CPU threads while training (0: leave torch's setting); on a CPU shared "
                               "with other jobs 1 thread can be many times faster for small nets")
    resume: bool = option(True, help="continue from checkpoints/last.ckpt when it exists")
    log_every: int = option(0, range=_EVERY, unit="steps",
                            help="write a scope=step row to loss.csv every N steps (0: epoch rows only)")
    save_every: int = option(0, range=_EVERY, unit="steps",
                             help="also write last.ckpt every N steps (0: at epoch ends only)")
    max_steps: int | None = option(None, range=(1, 10**12), unit="steps", default_text="no limit",
                                   help="stop for good after this many optimizer steps (the schedule still "
                                        "spans --epochs)")
    max_epochs: int | None = option(None, range=_COUNT, unit="epochs", default_text="no limit",
                                    help="stop (without writing model.ckpt) once this many epochs are done; "
                                         "rerun to continue")
    coord_loss: str = option("masked", choices=("masked", "plain"), marks=_RESUME,
                             help="coord net: masked (L1 on object pixels + --background-weight x L1 elsewhere) "
                                  "or plain L1")
    background_weight: float = option(0.1, range=(0, 1000), marks=_RESUME,
                                      help="weight of the background term of the masked coord loss")
    mask_head: bool = option(False, marks=_RESUME,
                             help="mdcn / mtdcn: give the net a mask channel (build_net(mask_head=True)): depth "
                                  "and texture are then learnt on object pixels only and the mask channel "
                                  "decides which pixels are object (off: the paper's nets, where empty pixels "
                                  "are a depth value)")
    evaluate: bool = option(True, flag="--no-eval", negate=True,
                            help="compute the loss on the --eval-split (when the data has one) after every epoch")
    eval_split: str = option("test", choices=("test", "val"), help=(
        "the split whose loss is loss.csv's test_loss (val: a validation split carved from the training "
        "models, which settings may be chosen on)"))
    quiet: bool = option(False, help="no progress bar or progress lines (the command then logs warnings only)")
    progress_every: float = progress_option()


def resolve_config(kind: str, config: TrainConfig, resolution: tuple[int, int] | None = None) -> TrainConfig:
    """A copy of ``config`` with every ``None`` field filled from its preset.

    ``resolution`` (H, W) of the data fits ``n_down`` of the ``cpu-small`` net
    (the largest power of two dividing both, at most 8 halvings) and is checked
    against the net size.
    """
    if kind not in KINDS:
        raise InputError("kind", f"must be one of {KINDS}, got {kind!r}")
    if config.preset not in PRESETS:
        raise InputError("--preset", f"must be one of {sorted(PRESETS)}, got {config.preset!r}")
    p = PRESETS[config.preset]
    c = dataclasses.replace(config)
    if c.net_size is None:
        size = dict(NET_SIZES[config.preset])
        if config.preset == "cpu-small" and resolution is not None:
            k = 0
            while k < 8 and resolution[0] % 2 ** (k + 1) == 0 and resolution[1] % 2 ** (k + 1) == 0:
                k += 1
            size["n_down"] = max(1, k)
        c.net_size = size
    else:
        c.net_size = dict(c.net_size)
    c.epochs = p["epochs"] if c.epochs is None else c.epochs
    if c.decay_epochs is None:  # the preset's, or the preset's fraction of a given length
        c.decay_epochs = p["decay_epochs"] if config.epochs is None else \
            int(c.epochs * p["decay_epochs"] / p["epochs"])
    c.lr = p["lr"][kind] if c.lr is None else c.lr
    c.batch_size = p["batch_size"][kind] if c.batch_size is None else c.batch_size
    c.betas = tuple(float(b) for b in c.betas)
    for name in ("epochs", "batch_size"):
        if getattr(c, name) < 1:
            raise InputError(_option(name), f"must be >= 1, got {getattr(c, name)}")
    if not 0 <= c.decay_epochs <= c.epochs:
        raise InputError("--decay-epochs", f"must be in [0, epochs={c.epochs}], got {c.decay_epochs}")
    if not c.lr > 0:
        raise InputError("--lr", f"lr must be > 0, got {c.lr}")
    if c.views not in ("all", "one"):
        raise InputError("--views", f"must be 'all' or 'one', got {c.views!r}")
    if c.mask_head and kind == "coord":
        raise InputError("--mask-head", "mask_head applies to the completion nets (mdcn, mtdcn) only")
    if c.coord_loss not in ("masked", "plain"):
        raise InputError("--coord-loss", f"coord_loss must be 'masked' or 'plain', got {c.coord_loss!r}")
    if c.amp_dtype not in ("bfloat16", "float16"):
        raise InputError("--amp-dtype", f"must be 'bfloat16' or 'float16', got {c.amp_dtype!r}")
    if c.device not in ("auto", "cpu", "cuda"):
        raise InputError("--device", f"must be auto, cpu or cuda, got {c.device!r}")
    for name in ("workers", "threads", "log_every", "save_every"):
        if getattr(c, name) < 0:
            raise InputError(_option(name), f"must be >= 0, got {getattr(c, name)}")
    for name in ("max_steps", "max_epochs"):
        if getattr(c, name) is not None and getattr(c, name) < 1:
            raise InputError(_option(name), f"must be >= 1, got {getattr(c, name)}")
    c.progress_every = check_every(c.progress_every)
    if resolution is not None:
        try:
            check_size(resolution[0], resolution[1], c.net_size["n_down"],
                       what=f"training data for preset {c.preset!r}")
        except ValueError as e:
            raise InputError("--n-down", str(e)) from None
    return c


def _option(name: str) -> str:
    """The command-line option of a :class:`TrainConfig` field (``batch_size`` -> ``--batch-size``)."""
    return flag_of(TrainConfig, name)


def lr_factor(epoch: int, epochs: int, decay_epochs: int) -> float:
    """Learning-rate multiplier of (0-based) ``epoch``: 1, then linear towards 0
    over the last ``decay_epochs`` epochs (pix2pix's rule: the last epoch gets
    ``1 / (decay_epochs + 1)``)."""
    return min(1.0, (epochs - epoch) / (decay_epochs + 1))


def _mix(*ints: int) -> int:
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
            g = torch.Generator().manual_seed(_mix(self.seed, self.epoch))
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


def _clamped_count(count: torch.Tensor) -> torch.Tensor:
    return count.clamp_min(1.0)


def loss_fn(kind: str, pred: torch.Tensor, batch: dict, coord_loss: str = "masked",
            background_weight: float = 0.1, norm=_clamped_count) -> torch.Tensor:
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
    (:meth:`_Dist.count_share`), so that the gradients DDP averages are those of the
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


def _on_device(kind: str, batch: dict, device: torch.device, encoded: bool = True) -> dict:
    """``batch`` moved to ``device``, and encoded there when its dataset's items are as stored
    (``encoded=False``, :func:`recon.data.encode_batch`)."""
    batch = {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
    if encoded:
        return batch
    from recon.data import encode_batch

    return encode_batch(kind, batch)


def _encoded(ds) -> bool:
    """Whether ``ds`` gives encoded items (every dataset but ours made with ``encoded=False``)."""
    return getattr(ds, "encoded", True)


def _sha256(path: Path) -> str | None:
    if not path.is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _open_datasets(kind: str, data, config: TrainConfig) -> tuple[Dataset, Dataset | None, str, str | None]:
    """(train set, test set or None, data description, manifest sha256)."""
    if isinstance(data, dict):
        if "train" not in data:
            raise ValueError("train: a dict of datasets must have a 'train' entry")
        return data["train"], data.get("test"), "<in-memory datasets>", None
    folder = check_folder(data, what="data folder")
    if not (folder / "manifest.yaml").is_file():
        raise InputError(folder, "holds no manifest.yaml (not a dataset folder)")
    from recon.data import make_dataset  # the shard reader; imported only when reading folders

    # items as stored: their batches are encoded on the training device (_on_device)
    train_set = make_dataset(kind, folder, "train", config.views, config.seed, encoded=False)
    test_set = None
    if config.evaluate:
        try:
            test_set = make_dataset(kind, folder, config.eval_split, config.views, config.seed, encoded=False)
        except (ValueError, KeyError, FileNotFoundError) as e:
            log.info("no %s split in %s (%s): not evaluating", config.eval_split, folder, e)
        if test_set is not None and len(test_set) == 0:
            test_set = None
    return train_set, test_set, str(folder.resolve()), _sha256(folder / "manifest.yaml")


def _item_shape(kind: str, item: dict, encoded: bool = True) -> tuple[tuple[int, int], int | None]:
    if not encoded:
        from recon.data import encode_batch

        item = {k: v[0] for k, v in encode_batch(kind, default_collate([item])).items()}
    x = net_input(kind, item)
    want = NET_KINDS[kind][0]
    if kind == "coord":
        if x.dim() != 3 or x.shape[0] != want:
            raise ValueError(f"train: coord items need 'rgb' of shape (3, H, W), got {tuple(x.shape)}")
        return (int(x.shape[1]), int(x.shape[2])), None
    if x.dim() != 4 or x.shape[1] != want:
        raise ValueError(f"train: {kind} items need 'input' of shape (V, {want}, H, W), got {tuple(x.shape)}")
    return (int(x.shape[2]), int(x.shape[3])), int(x.shape[0])


def net_spec(kind: str, config: TrainConfig, views: int | None) -> dict:
    """The ``build_net`` keyword arguments of a resolved config."""
    spec = dict(config.net_size)
    if views is not None:
        spec["views"] = views
    if config.mask_head:
        spec["mask_head"] = True
    return spec


class _Dist:
    """The distributed context (single process when WORLD_SIZE <= 1)."""

    def __init__(self, device_opt: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        want_cuda = device_opt == "cuda" or (device_opt == "auto" and torch.cuda.is_available())
        if want_cuda and not torch.cuda.is_available():
            raise InputError("--device", "cuda: no CUDA device is available here")
        if want_cuda:
            self.device = torch.device("cuda", self.local_rank if self.world > 1 else torch.cuda.current_device())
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
            return _clamped_count(count)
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


def _read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _write_rows(path: Path, rows: list[dict]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_CSV_FIELDS)
        w.writeheader()
        w.writerows(rows)


@torch.no_grad()
def evaluate(kind: str, model: nn.Module, loader: DataLoader, config: TrainConfig,
             device: torch.device, dist: _Dist | None = None) -> dict:
    """Mean loss per item over ``loader`` (and, for coord, the masked L1: mean
    |error| over object pixels and channels), in eval mode."""
    was_training = model.training
    model.eval()
    tot_loss = tot_items = err_sum = err_cnt = 0.0
    for batch in loader:
        batch = _on_device(kind, batch, device, _encoded(loader.dataset))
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


def _config_dict(kind: str, cfg: TrainConfig, data_desc: str, manifest_sha: str | None, spec: dict,
                 resolution: tuple[int, int]) -> dict:
    d = dataclasses.asdict(cfg)
    d["betas"] = list(cfg.betas)
    return {"kind": kind, "config": d, "net": spec, "resolution": list(resolution), "data": data_desc,
            "data_manifest_sha256": manifest_sha, "torch_version": torch.__version__}


def _stored_config(path: Path) -> dict:
    """The ``config.json`` of a run being resumed; InputError naming it when it is unreadable."""
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(path, f"is unreadable ({e}), which blocks resuming: delete it (the settings are "
                               "also in checkpoints/last.ckpt) or pass --no-resume to start over") from None
    if not isinstance(stored, dict) or not isinstance(stored.get("config", {}), dict):
        raise InputError(path, "is not the config.json of a run (no 'config' object): delete it "
                               "or pass --no-resume to start over")
    return stored


def _check_resume(stored: dict, kind: str, cfg: TrainConfig, path: Path) -> None:
    now = dataclasses.asdict(cfg)
    now["betas"] = list(cfg.betas)
    old = stored.get("config", {})
    bad = [k for k in marked(TrainConfig, "resume_check") if json.dumps(old.get(k)) != json.dumps(now.get(k))]
    if stored.get("kind") != kind:
        bad.insert(0, "kind")
    if bad:
        detail = ", ".join(f"{k}: {old.get(k, stored.get(k))!r} -> {now.get(k, kind)!r}" for k in bad)
        raise InputError(path, f"was made with other settings ({detail}); "
                               "use the same settings to resume or --no-resume to start over")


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


def _rank_rng(tensors: dict, meta: dict, rank: int) -> tuple[dict, dict]:
    """The RNG states of ``rank`` in a training checkpoint (rank 0's when it holds no others:
    a checkpoint of a single-process run, or of an earlier version)."""
    ranks = meta.get("rng_ranks") or []
    if rank == 0 or rank > len(ranks):
        if rank:
            log.warning("the checkpoint holds no RNG states of rank %d: it continues rank 0's stream", rank)
        return tensors, meta["rng"]
    prefix = f"rank{rank}."
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}, ranks[rank - 1]


def train(kind: str, data, out: str | os.PathLike, config: TrainConfig | None = None) -> dict:
    """Train the net of ``kind`` on ``data`` into the run folder ``out``.

    Args:
        kind: ``"coord"``, ``"mdcn"`` or ``"mtdcn"``.
        data: a build folder read with ``recon.data.make_dataset`` (split
            ``train``; ``test`` is evaluated when present), or a dict
            ``{"train": Dataset, "test": Dataset}`` of datasets with the same items.
        out: the run folder (created).
        config: :class:`TrainConfig`; presets fill its ``None`` fields.

    Returns a summary dict: ``finished`` (the schedule or ``max_steps`` ended),
    ``epochs_done``, ``step``, ``train_loss`` (mean of the last epoch),
    ``test_loss`` / ``test_masked_l1`` (last evaluation, if any), ``seconds``,
    ``model`` (path of model.ckpt or None) and the run folder.
    """
    config = TrainConfig() if config is None else config
    if kind not in KINDS:
        raise ValueError(f"train: kind must be one of {KINDS}, got {kind!r}")
    out = Path(out)
    threads = torch.get_num_threads()
    if config.threads:
        torch.set_num_threads(config.threads)
    dist = _Dist(config.device)
    try:
        with contextlib.ExitStack() as hold:
            return _train(kind, data, out, config, dist, hold)
    finally:
        dist.close()
        torch.set_num_threads(threads)


def _train(kind: str, data, out: Path, config: TrainConfig, dist: _Dist, hold: contextlib.ExitStack) -> dict:
    setup = _prepare(kind, data, out, config, dist)
    state = _read_state(setup)
    trainer = _Trainer(setup, state)
    _write_run_folder(setup, trainer.pos.rows, state is not None, hold)
    trainer.make_loaders()
    return trainer.run()


@dataclass
class _Setup:
    """What a run is made of, checked and resolved before anything is written."""

    kind: str
    cfg: TrainConfig
    dist: _Dist
    out: Path
    train_set: Dataset
    test_set: Dataset | None
    data_desc: str
    manifest_sha: str | None
    resolution: tuple[int, int]
    spec: dict
    use_amp: bool

    @property
    def per_rank(self) -> int:
        return self.cfg.batch_size // self.dist.world

    @property
    def last_path(self) -> Path:
        return self.out / "checkpoints" / "last.ckpt"

    @property
    def csv_path(self) -> Path:
        return self.out / "loss.csv"


def _prepare(kind: str, data, out: Path, config: TrainConfig, dist: _Dist) -> _Setup:
    """Open the datasets, resolve ``config`` against them and check it."""
    if out.exists() and not out.is_dir():
        raise InputError(out, "is a file, not a run folder")
    train_set, test_set, data_desc, manifest_sha = _open_datasets(kind, data, config)
    if len(train_set) == 0:
        raise ValueError(f"train: the train split of {data_desc} is empty")
    resolution, views = _item_shape(kind, train_set[0], _encoded(train_set))
    cfg = resolve_config(kind, config, resolution)
    if cfg.batch_size % dist.world:
        raise ValueError(f"train: batch size {cfg.batch_size} is not divisible by WORLD_SIZE={dist.world}")
    use_amp = cfg.amp and dist.device.type == "cuda"
    if cfg.amp and not use_amp:
        log.warning("--amp needs CUDA; training in float32 on %s", dist.device)
    return _Setup(kind, cfg, dist, out, train_set, test_set, data_desc, manifest_sha, resolution,
                  net_spec(kind, cfg, views), use_amp)


def _read_state(s: _Setup) -> tuple[dict, dict] | None:
    """``(tensors, meta)`` of the ``last.ckpt`` a run resumes from, checked to be a training state
    made with the same settings; None for a fresh run."""
    if not (s.cfg.resume and s.last_path.is_file()):
        return None
    state_t, state_m = ck.load_checkpoint(s.last_path)
    missing = [k for k in _STATE_KEYS if k not in state_m]
    if missing:
        raise ck.CheckpointError(f"{s.last_path}: not a training state (its meta lacks {', '.join(missing)}); "
                                 "pass --no-resume to start over")
    config_json = s.out / "config.json"
    stored = _stored_config(config_json) if config_json.is_file() \
        else {"kind": state_m.get("kind"), "config": state_m.get("config", {})}
    _check_resume(stored, s.kind, s.cfg, s.out)
    return state_t, state_m


def _write_run_folder(s: _Setup, rows: list[dict], resuming: bool, hold: contextlib.ExitStack) -> None:
    """Every check is done: lock the run folder (held by ``hold``), clear what a killed or earlier
    run left, write config.json and loss.csv (rank 0); all ranks wait for it."""
    if s.dist.main:
        out, ckpt_dir = s.out, s.last_path.parent
        hold.enter_context(folder_lock(out, f"recon train {s.kind}"))
        ckpt_dir.mkdir(exist_ok=True)
        for folder in (out, ckpt_dir):  # temporaries of a killed run
            remove_temporaries(folder)
        for old in [*ckpt_dir.glob(".*.ckpt.tmp-*"), out / "loss.csv.tmp"]:  # names of earlier versions
            old.unlink(missing_ok=True)
        if not resuming:  # a fresh run: no files of an earlier run may stay behind
            for stale in (s.last_path, out / "model.ckpt"):
                stale.unlink(missing_ok=True)
        info = _config_dict(s.kind, s.cfg, s.data_desc, s.manifest_sha, s.spec, s.resolution)
        atomic_json(out / "config.json", info, indent=2, sort_keys=False)
        _write_rows(s.csv_path, rows)
    s.dist.barrier()


@dataclass
class _Position:
    """Where a run is: what ``last.ckpt`` stores besides the weights, optimizer and RNG states."""

    epoch: int = 0
    batch: int = 0                 # batches done in the current epoch
    step: int = 0
    elapsed: float = 0.0           # seconds of the earlier sessions of a resumed run
    acc: dict = field(default_factory=lambda: {"epoch_sum": 0.0, "epoch_n": 0, "log_sum": 0.0, "log_n": 0})
    rows: list[dict] = field(default_factory=list)  # of loss.csv


class _Trainer:
    """The net, its optimizer and the loop of a run (:func:`train`)."""

    def __init__(self, s: _Setup, state: tuple[dict, dict] | None):
        cfg = s.cfg
        self.s, self.cfg, self.dist, self.device = s, cfg, s.dist, s.dist.device
        seed_everything(cfg.seed)
        self.model = build_net(s.kind, **s.spec).to(self.device)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr, betas=cfg.betas)
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt, lambda e: lr_factor(e, cfg.epochs, cfg.decay_epochs))
        self.scaler = torch.amp.GradScaler("cuda") if s.use_amp and cfg.amp_dtype == "float16" else None
        self.amp_dtype = getattr(torch, cfg.amp_dtype)
        self.pos = _Position()
        self.state_t, self.state_m = state if state is not None else ({}, {})
        if state is not None:
            self._restore()
        self.last_eval: dict = {}
        self.train_loss = None
        ep_rows = [r for r in self.pos.rows if r["scope"] == "epoch"]
        if ep_rows:
            self.train_loss = float(ep_rows[-1]["train_loss"])

    def _restore(self) -> None:
        """Weights, optimizer, scheduler, scaler and position from the resumed ``last.ckpt``."""
        state_t, state_m, p, last = self.state_t, self.state_m, self.pos, self.s.last_path
        try:
            self.model.load_state_dict(ck.tensors_to_state_dict(state_t, "model."))
            self.opt.load_state_dict(ck.tensors_to_optimizer(state_t, state_m["optimizer"], "optim."))
            self.sched.load_state_dict(state_m["scheduler"])
            if self.scaler is not None and state_m.get("scaler"):
                self.scaler.load_state_dict(state_m["scaler"])
            p.epoch, p.batch, p.step = (int(state_m[k]) for k in ("epoch", "batch", "step"))
            p.elapsed, p.acc = float(state_m["elapsed"]), dict(state_m["accum"])
            if p.batch:  # a mid-epoch checkpoint restores its RNG states when its epoch starts
                state_t["rng.torch"], state_m["rng"]["numpy"], state_m["rng"]["python"]  # noqa: B018
            if not 0 <= p.epoch <= self.cfg.epochs or not 0 <= p.batch or p.step < 0:
                raise ValueError(f"position epoch {p.epoch}, batch {p.batch}, step {p.step} is out of range")
            p.rows = _read_rows(self.s.csv_path)[:int(state_m["loss_rows"])]
        except (KeyError, TypeError, ValueError, IndexError, RuntimeError, AttributeError) as e:
            raise ck.CheckpointError(f"{last}: cannot resume from it ({type(e).__name__}: {e}); "
                                     "pass --no-resume to start over") from None
        log.info("resuming %s from epoch %d, batch %d, step %d", self.s.out, p.epoch, p.batch, p.step)

    def make_loaders(self) -> None:
        """The DDP wrapper (several ranks), the epoch sampler and the data loaders."""
        s, cfg, dist, device = self.s, self.cfg, self.dist, self.device
        self.net = self.model
        if dist.world > 1:
            sync_batch_norm(self.model, device)
            self.net = nn.parallel.DistributedDataParallel(
                self.model, device_ids=[device.index] if device.type == "cuda" else None)
        self.sampler = EpochSampler(len(s.train_set), cfg.seed, True, dist.rank, dist.world)
        pin = device.type == "cuda"
        self.loader_gen = torch.Generator()
        # persistent workers: each checks a shard's checksums once per run, not once per epoch
        # (bench/train_throughput.py); the sampler, in this process, still orders every epoch
        keep = cfg.workers > 0
        self.loader = DataLoader(s.train_set, batch_size=s.per_rank, sampler=self.sampler,
                                 num_workers=cfg.workers, pin_memory=pin, generator=self.loader_gen,
                                 drop_last=False, persistent_workers=keep)
        self.batches_per_epoch = math.ceil(math.ceil(len(s.train_set) / dist.world) / s.per_rank)
        self.test_loader = None
        if s.test_set is not None and cfg.evaluate:
            self.test_loader = DataLoader(
                s.test_set, batch_size=s.per_rank, num_workers=cfg.workers, pin_memory=pin,
                sampler=EpochSampler(len(s.test_set), cfg.seed, False, dist.rank, dist.world),
                persistent_workers=keep)

    def save_last(self, ep: int, bdone: int) -> None:
        """Write ``last.ckpt`` at epoch ``ep`` after ``bdone`` of its batches (a collective: every
        rank calls it, rank 0 writes)."""
        s, cfg, p = self.s, self.cfg, self.pos
        rngs = self.dist.gather_objects(ck.rng_state())
        if not self.dist.main:
            return
        opt_t, opt_m = ck.optimizer_to_tensors(self.opt.state_dict(), "optim.")
        rng_t, rng_m = rngs[0]
        for r, (t_r, _) in enumerate(rngs[1:], 1):
            rng_t = {**rng_t, **{f"rank{r}.{k}": v for k, v in t_r.items()}}
        tensors = {**ck.state_dict_to_tensors(self.model.state_dict(), "model."), **opt_t, **rng_t}
        meta = {"kind": s.kind, "net": s.spec, "resolution": list(s.resolution), "epoch": ep, "batch": bdone,
                "step": p.step, "elapsed": self.seconds(), "accum": p.acc, "loss_rows": len(p.rows),
                "optimizer": {**opt_m, "lr": cfg.lr, "betas": list(cfg.betas)},
                "scheduler": ck.scheduler_state(self.sched),
                "scaler": self.scaler.state_dict() if self.scaler else None,
                "rng": rng_m, "rng_ranks": [m_r for _, m_r in rngs[1:]],
                "config": dataclasses.asdict(cfg) | {"betas": list(cfg.betas)},
                "world_size": self.dist.world}
        ck.save_checkpoint(s.last_path, tensors, meta)

    def seconds(self) -> float:
        """Training seconds so far, earlier sessions of a resumed run included."""
        return self.pos.elapsed + (time.perf_counter() - self.t0)

    def run(self) -> dict:
        """Train until the schedule, ``max_steps`` or ``max_epochs`` ends; the summary of :func:`train`."""
        cfg, p = self.cfg, self.pos
        self.t0 = time.perf_counter()
        self.show_bar = not cfg.quiet and self.dist.main and on_terminal()
        self.lines = self._progress_lines()
        stopped_by_steps = cfg.max_steps is not None and p.step >= cfg.max_steps
        self.model.train()
        while p.epoch < cfg.epochs and not stopped_by_steps:
            if cfg.max_epochs is not None and p.epoch >= cfg.max_epochs:
                break
            stopped_by_steps = self._train_epoch()
            if p.batch < self.batches_per_epoch:        # stopped by max_steps inside the epoch
                self.save_last(p.epoch, p.batch)
                break
            self._end_epoch()
        self.lines.close()
        return self._finish(p.epoch >= cfg.epochs or stopped_by_steps)

    def _progress_lines(self) -> ProgressLog:
        """The progress lines of this session (rank 0, not quiet, no bar): steps to the end of the
        schedule, of ``max_epochs`` or ``max_steps``, whichever comes first."""
        cfg, p = self.cfg, self.pos
        end_epoch = cfg.epochs if cfg.max_epochs is None else min(cfg.epochs, cfg.max_epochs)
        total = p.step + max(0, (end_epoch - p.epoch) * self.batches_per_epoch - p.batch)
        if cfg.max_steps is not None:
            total = min(total, max(cfg.max_steps, p.step))
        return ProgressLog(f"train {self.s.kind}", total, "step", cfg.progress_every, done=p.step,
                           enabled=not cfg.quiet and self.dist.main and not self.show_bar)

    def _train_epoch(self) -> bool:
        """One epoch, or the rest of a resumed one; True when ``max_steps`` stopped it."""
        cfg, dist, p = self.cfg, self.dist, self.pos
        if p.batch == 0:
            seed_everything(_mix(cfg.seed, p.epoch, dist.rank))
        else:
            ck.set_rng_state(*_rank_rng(self.state_t, self.state_m, dist.rank))
        self.sampler.set_epoch(p.epoch, p.batch * self.s.per_rank)
        self.loader_gen.manual_seed(_mix(cfg.seed, p.epoch, 1 + dist.rank))
        self.lr_now = self.opt.param_groups[0]["lr"]
        bar = None
        if self.show_bar:
            from tqdm import tqdm

            bar = tqdm(total=len(self.loader) + p.batch, initial=p.batch, leave=False, dynamic_ncols=True,
                       desc=f"{self.s.kind} epoch {p.epoch + 1}/{cfg.epochs}")
        stopped = False
        for batch in self.loader:
            lv = self._step(batch)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{lv:.4f}")
            self.lines.update(1, f"epoch {p.epoch + 1}/{cfg.epochs}, batch {p.batch}/{self.batches_per_epoch}", lv)
            if cfg.log_every and p.step % cfg.log_every == 0:
                self._step_row()
            if cfg.save_every and p.step % cfg.save_every == 0:
                self.save_last(p.epoch, p.batch)
            if cfg.max_steps is not None and p.step >= cfg.max_steps:
                stopped = True
                break
        if bar is not None:
            bar.close()
        return stopped

    def _step(self, batch: dict) -> float:
        """One optimizer step on ``batch``; its loss."""
        cfg, p, kind = self.cfg, self.pos, self.s.kind
        batch = _on_device(kind, batch, self.device, _encoded(self.s.train_set))
        with torch.autocast(device_type=self.device.type, dtype=self.amp_dtype, enabled=self.s.use_amp):
            pred = self.net(net_input(kind, batch))
        loss = loss_fn(kind, pred.float(), batch, cfg.coord_loss, cfg.background_weight, self.dist.count_share)
        self.opt.zero_grad(set_to_none=True)
        if self.scaler is not None:
            self.scaler.scale(loss).backward()
            self.scaler.step(self.opt)
            self.scaler.update()
        else:
            loss.backward()
            self.opt.step()
        lv = float(loss.detach())
        if not math.isfinite(lv):
            raise FloatingPointError(f"train: loss became {lv} at epoch {p.epoch + 1}, step {p.step + 1}")
        p.step += 1
        p.batch += 1
        p.acc["epoch_sum"] += lv
        p.acc["epoch_n"] += 1
        p.acc["log_sum"] += lv
        p.acc["log_n"] += 1
        return lv

    def _step_row(self) -> None:
        """A ``scope=step`` row of loss.csv: the mean train loss since the previous one."""
        p = self.pos
        mean = self.dist.all_sum([p.acc["log_sum"], p.acc["log_n"]])
        p.rows.append({"scope": "step", "epoch": p.epoch + 1, "step": p.step, "lr": self.lr_now,
                       "train_loss": mean[0] / max(mean[1], 1), "test_loss": "", "test_masked_l1": "",
                       "seconds": round(self.seconds(), 3)})
        p.acc["log_sum"], p.acc["log_n"] = 0.0, 0
        if self.dist.main:
            _write_rows(self.s.csv_path, p.rows)
        log.info("epoch %d step %d loss %.5f", p.epoch + 1, p.step, p.rows[-1]["train_loss"])

    def _end_epoch(self) -> None:
        """The end of an epoch: the scheduler's step, the test loss, the epoch row, ``last.ckpt``."""
        cfg, dist, p = self.cfg, self.dist, self.pos
        tot = dist.all_sum([p.acc["epoch_sum"], p.acc["epoch_n"]])
        self.train_loss = tot[0] / max(tot[1], 1)
        self.sched.step()
        p.epoch += 1
        p.batch = 0
        self.last_eval = evaluate(self.s.kind, self.net, self.test_loader, cfg, self.device, dist) \
            if self.test_loader is not None else {}
        p.rows.append({"scope": "epoch", "epoch": p.epoch, "step": p.step, "lr": self.lr_now,
                       "train_loss": self.train_loss, "test_loss": self.last_eval.get("test_loss", ""),
                       "test_masked_l1": self.last_eval.get("test_masked_l1", ""),
                       "seconds": round(self.seconds(), 3)})
        p.acc = {"epoch_sum": 0.0, "epoch_n": 0, "log_sum": p.acc["log_sum"], "log_n": p.acc["log_n"]}
        if dist.main:
            _write_rows(self.s.csv_path, p.rows)
        self.save_last(p.epoch, 0)
        log.info("epoch %d/%d step %d lr %.3g train %.5f%s", p.epoch, cfg.epochs, p.step, self.lr_now,
                 self.train_loss, "".join(f" {k} {v:.5f}" for k, v in self.last_eval.items()))

    def _finish(self, finished: bool) -> dict:
        """Write ``model.ckpt`` when the run is finished (rank 0); the summary of :func:`train`."""
        s, p = self.s, self.pos
        model_path = None
        if finished and self.dist.main:
            model_path = s.out / "model.ckpt"
            ck.save_checkpoint(model_path, ck.state_dict_to_tensors(self.model.state_dict(), "model."),
                               {"kind": s.kind, "net": s.spec, "resolution": list(s.resolution),
                                "epoch": p.epoch, "step": p.step,
                                "config": dataclasses.asdict(s.cfg) | {"betas": list(s.cfg.betas)},
                                "data": s.data_desc, "data_manifest_sha256": s.manifest_sha})
        self.dist.barrier()
        return {"run": str(s.out), "kind": s.kind, "finished": finished, "epochs_done": p.epoch, "step": p.step,
                "train_loss": self.train_loss, **self.last_eval, "seconds": self.seconds(),
                "model": str(model_path) if model_path else None}


def check_run(run) -> Path:
    """The ``model.ckpt`` path of run folder ``run`` (or ``run`` itself if it is a ``.ckpt`` file).

    Raises :class:`InputError` naming the folder when it or its ``model.ckpt`` is missing.
    """
    path = Path(run)
    if path.is_file():
        return path
    if not path.exists():
        raise InputError(path, "no such run folder")
    if not path.is_dir():
        raise InputError(path, "is neither a run folder nor a checkpoint file")
    ckpt = path / "model.ckpt"
    if not ckpt.is_file():
        raise InputError(path, "run folder has no model.ckpt (is the training finished?)")
    return ckpt


def load_run(run_dir: str | os.PathLike, device: str | torch.device = "cpu",
             kind: str | None = None) -> tuple[nn.Module, dict]:
    """The trained net of a run folder (its ``model.ckpt``; or a ``.ckpt`` file
    written by :func:`train`) in eval mode on ``device``, and the checkpoint meta
    (``kind``, ``net`` (build_net arguments), ``epoch``, ``step``, ``config``, ...).

    Raises :class:`InputError` naming the run when it is missing (:func:`check_run`) or,
    with ``kind``, holds another kind of net; :class:`~recon.checkpoint.CheckpointError`
    for a checkpoint that cannot be used.
    """
    path = check_run(run_dir)
    tensors, meta = ck.load_checkpoint(path)
    if meta.get("kind") not in KINDS or not isinstance(meta.get("net"), dict):
        raise ck.CheckpointError(f"{path}: not a trained-net checkpoint (no kind/net in its meta)")
    if kind is not None and meta["kind"] != kind:
        raise InputError(run_dir, f"holds a {meta['kind']!r} net, expected {kind!r}")
    _check_net_spec(meta["net"], path)
    try:
        model = build_net(meta["kind"], **meta["net"])
        model.load_state_dict(ck.tensors_to_state_dict(tensors, "model."))
    except (RuntimeError, ValueError) as e:
        raise ck.CheckpointError(f"{path}: weights do not fit the net {meta['kind']} {meta['net']}: {e}") from e
    return model.to(device).eval(), meta


#: ``build_net`` size arguments a checkpoint's ``net`` meta may hold, with their allowed ranges
#: (an unknown key or a size beyond these is refused before any memory is spent on it).
NET_SPEC_RANGES = {"n_down": (1, 8), "base": (1, 1024), "max_channels": (1, 4096), "dropout_inner": (0, 8),
                   "views": (1, 64)}


def _check_net_spec(spec: dict, path) -> None:
    for key, value in spec.items():
        if key == "mask_head":
            if not isinstance(value, bool):
                raise ck.CheckpointError(f"{path}: net meta 'mask_head' must be true or false, got {value!r}")
            continue
        if key not in NET_SPEC_RANGES:
            raise ck.CheckpointError(f"{path}: unknown key {key!r} in the net meta "
                                     f"(known: {', '.join([*NET_SPEC_RANGES, 'mask_head'])})")
        lo, hi = NET_SPEC_RANGES[key]
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ck.CheckpointError(f"{path}: net meta {key!r} must be an integer in {lo}..{hi}, got {value!r}")
