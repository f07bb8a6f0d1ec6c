"""The training settings: :class:`TrainConfig` (each field also an option of ``python -m recon
train``), the :data:`PRESETS` that fill its ``None`` fields (:func:`resolve_config`), and the
``build_net`` size arguments of a run (:func:`net_spec`, :data:`NET_SPEC_RANGES`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from common.errors import InputError
from common.options import check_values, flag_of, option
from common.progress import check_every, progress_option
from recon.device import device_option, resolve_device
from recon.nets import NET_KINDS, NET_SIZES, check_size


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
    ema: float = option(0.0, range=(0, 0.99999), marks=_RESUME,
                        help="decay per step of an exponential moving average of the weights and batch-norm "
                             "statistics (torch.optim.swa_utils.AveragedModel), which the test loss and "
                             "model.ckpt then use (0: off, the last step's weights)")
    views: str = option("all", choices=("all", "one"), marks=_RESUME,
                        help="coord: all input views of each object are items, or one (the first) per object")
    seed: int = option(0, range=(0, 2**63 - 1), marks=_RESUME,
                       help="seeds weights, shuffling, dropout and the datasets")
    device: str = device_option("auto")
    amp: bool = option(False, marks=_RESUME, help="mixed precision with torch.autocast on CUDA (ignored on CPU)")
    channels_last: bool = option(True, flag="--no-channels-last", negate=True, help=(
        "keep the net's weights and activations channels-last (NHWC): the same net, about 10% less "
        "time per CPU step of the completion nets (bench/train.py --layouts); off: NCHW"))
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
    check_values(TrainConfig, ema=c.ema)  # its declared range (the command line checks it the same way)
    if c.views not in ("all", "one"):
        raise InputError("--views", f"must be 'all' or 'one', got {c.views!r}")
    if c.mask_head and kind == "coord":
        raise InputError("--mask-head", "mask_head applies to the completion nets (mdcn, mtdcn) only")
    if c.coord_loss not in ("masked", "plain"):
        raise InputError("--coord-loss", f"coord_loss must be 'masked' or 'plain', got {c.coord_loss!r}")
    if c.amp_dtype not in ("bfloat16", "float16"):
        raise InputError("--amp-dtype", f"must be 'bfloat16' or 'float16', got {c.amp_dtype!r}")
    resolve_device(c.device, "--device")  # a name torch does not know, or a CUDA device not here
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


def net_spec(kind: str, config: TrainConfig, views: int | None) -> dict:
    """The ``build_net`` keyword arguments of a resolved config."""
    spec = dict(config.net_size)
    if views is not None:
        spec["views"] = views
    if config.mask_head:
        spec["mask_head"] = True
    return spec


#: ``build_net`` size arguments a checkpoint's ``net`` meta may hold, with their allowed ranges
#: (an unknown key or a size beyond these is refused before any memory is spent on it).
NET_SPEC_RANGES = {"n_down": (1, 8), "base": (1, 1024), "max_channels": (1, 4096), "dropout_inner": (0, 8),
                   "views": (1, 64)}
