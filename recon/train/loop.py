"""Training of the 2D-3D net, MDCN and MTDCN (:func:`train`; the command line:
``python -m recon train coord|mdcn|mtdcn``, :mod:`recon.commands.train`).

A run folder holds:

* ``config.json``: the resolved :class:`~recon.train.config.TrainConfig`, the net kind and size,
  the data folder and the sha256 of its ``manifest.yaml``;
* ``loss.csv``: one row per epoch (``scope=epoch``: mean train loss, and as
  ``test_loss`` the loss on ``--eval-split`` (``test``, or ``val``) when the data
  has it) and, with ``--log-every N``, one row every N
  steps (``scope=step``: mean train loss since the previous row);
* ``checkpoints/last.ckpt``: everything needed to resume (weights, Adam state,
  scheduler, RNG states, position in the epoch), written at every epoch end
  and every ``--save-every`` steps;
* ``model.ckpt`` at the end: the weights and the meta that rebuild the net
  (:func:`recon.train.runs.load_run`).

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
:class:`~recon.train.distributed.GlobalBatchNorm2d` on CPU), and the masked losses divide by the object
pixel count of the global batch (:func:`~recon.train.losses.loss_fn` ``norm``); only dropout differs
(each rank draws its own masks). A checkpoint stores every rank's RNG states, so a
DDP run resumed mid-epoch ends as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, default_collate

from common.errors import InputError
from common.files import check_folder
from common.progress import ProgressLog, on_terminal
from recon.nets import NET_KINDS, build_net
from recon.train import checkpoint as ck
from recon.train.config import KINDS, TrainConfig, net_spec, resolve_config
from recon.train.distributed import Dist, rank_rng, sync_batch_norm
from recon.train.losses import evaluate, gives_encoded, loss_fn, net_input, to_device
from recon.train.runs import file_sha256, read_rows, read_state, write_rows, write_run_folder
from recon.train.schedule import EpochSampler, lr_factor, mix_seed, seed_everything

log = logging.getLogger(__name__)


def _open_datasets(kind: str, data, config: TrainConfig) -> tuple[Dataset, Dataset | None, str, str | None]:
    """(train set, test set or None, data description, manifest sha256)."""
    if isinstance(data, dict):
        if "train" not in data:
            raise ValueError("train: a dict of datasets must have a 'train' entry")
        return data["train"], data.get("test"), "<in-memory datasets>", None
    folder = check_folder(data, what="data folder")
    if not (folder / "manifest.yaml").is_file():
        raise InputError(folder, "holds no manifest.yaml (not a dataset folder)")
    from recon.data.datasets import make_dataset  # the shard reader; imported only when reading folders

    # items as stored: their batches are encoded on the training device (to_device)
    train_set = make_dataset(kind, folder, "train", config.views, config.seed, encoded=False)
    test_set = None
    if config.evaluate:
        try:
            test_set = make_dataset(kind, folder, config.eval_split, config.views, config.seed, encoded=False)
        except (ValueError, KeyError, FileNotFoundError) as e:
            log.info("no %s split in %s (%s): not evaluating", config.eval_split, folder, e)
        if test_set is not None and len(test_set) == 0:
            test_set = None
    return train_set, test_set, str(folder.resolve()), file_sha256(folder / "manifest.yaml")


def _item_shape(kind: str, item: dict, encoded: bool = True) -> tuple[tuple[int, int], int | None]:
    if not encoded:
        from recon.data.items import encode_batch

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


def train(kind: str, data, out: str | os.PathLike, config: TrainConfig | None = None) -> dict:
    """Train the net of ``kind`` on ``data`` into the run folder ``out``.

    Args:
        kind: ``"coord"``, ``"mdcn"`` or ``"mtdcn"``.
        data: a build folder read with ``recon.data.datasets.make_dataset`` (split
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
    dist = Dist(config.device)
    try:
        with contextlib.ExitStack() as hold:
            return _train(kind, data, out, config, dist, hold)
    finally:
        dist.close()
        torch.set_num_threads(threads)


def _train(kind: str, data, out: Path, config: TrainConfig, dist: Dist, hold: contextlib.ExitStack) -> dict:
    setup = _prepare(kind, data, out, config, dist)
    state = read_state(setup)
    trainer = _Trainer(setup, state)
    write_run_folder(setup, trainer.pos.rows, state is not None, hold)
    trainer.make_loaders()
    return trainer.run()


@dataclass
class _Setup:
    """What a run is made of, checked and resolved before anything is written."""

    kind: str
    cfg: TrainConfig
    dist: Dist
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


def _prepare(kind: str, data, out: Path, config: TrainConfig, dist: Dist) -> _Setup:
    """Open the datasets, resolve ``config`` against them and check it."""
    if out.exists() and not out.is_dir():
        raise InputError(out, "is a file, not a run folder")
    train_set, test_set, data_desc, manifest_sha = _open_datasets(kind, data, config)
    if len(train_set) == 0:
        raise ValueError(f"train: the train split of {data_desc} is empty")
    resolution, views = _item_shape(kind, train_set[0], gives_encoded(train_set))
    cfg = resolve_config(kind, config, resolution)
    if cfg.batch_size % dist.world:
        raise ValueError(f"train: batch size {cfg.batch_size} is not divisible by WORLD_SIZE={dist.world}")
    use_amp = cfg.amp and dist.device.type == "cuda"
    if cfg.amp and not use_amp:
        log.warning("--amp needs CUDA; training in float32 on %s", dist.device)
    return _Setup(kind, cfg, dist, out, train_set, test_set, data_desc, manifest_sha, resolution,
                  net_spec(kind, cfg, views), use_amp)


@dataclass
class _Position:
    """Where a run is: what ``last.ckpt`` stores besides the weights, optimizer and RNG states."""

    epoch: int = 0
    batch: int = 0                 # batches done in the current epoch
    step: int = 0
    elapsed: float = 0.0           # seconds of the earlier sessions of a resumed run
    acc: dict = field(default_factory=lambda: {"epoch_sum": 0.0, "epoch_n": 0, "log_sum": 0.0, "log_n": 0})
    rows: list[dict] = field(default_factory=list)  # of loss.csv


def _match_layouts(opt: torch.optim.Optimizer) -> None:
    """Give each optimizer state tensor its parameter's memory layout (a checkpoint stores them
    contiguous; the fused update reads a state and its parameter element by element in memory)."""
    for group in opt.param_groups:
        for p in group["params"]:
            for k, v in opt.state.get(p, {}).items():
                if isinstance(v, torch.Tensor) and v.shape == p.shape and v.stride() != p.stride():
                    opt.state[p][k] = torch.empty_like(p).copy_(v)


class _Trainer:
    """The net, its optimizer and the loop of a run (:func:`train`)."""

    def __init__(self, s: _Setup, state: tuple[dict, dict] | None):
        cfg = s.cfg
        self.s, self.cfg, self.dist, self.device = s, cfg, s.dist, s.dist.device
        seed_everything(cfg.seed)
        self.model = build_net(s.kind, **s.spec).to(self.device)
        if cfg.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        # fused: one kernel for every parameter's update (bench/train.py --layouts)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr, betas=cfg.betas, fused=True)
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt, lambda e: lr_factor(e, cfg.epochs, cfg.decay_epochs))
        # the moving average of the weights (and of the batch-norm statistics), which evaluation and
        # model.ckpt use: it smooths the last steps' noise out of the result
        self.ema = torch.optim.swa_utils.AveragedModel(
            self.model, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(cfg.ema),
            use_buffers=True) if cfg.ema else None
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
            if self.ema is not None:
                self.ema.load_state_dict(ck.tensors_to_state_dict(state_t, "ema."))
            self.opt.load_state_dict(ck.tensors_to_optimizer(state_t, state_m["optimizer"], "optim."))
            _match_layouts(self.opt)
            self.sched.load_state_dict(state_m["scheduler"])
            if self.scaler is not None and state_m.get("scaler"):
                self.scaler.load_state_dict(state_m["scaler"])
            p.epoch, p.batch, p.step = (int(state_m[k]) for k in ("epoch", "batch", "step"))
            p.elapsed, p.acc = float(state_m["elapsed"]), dict(state_m["accum"])
            if p.batch:  # a mid-epoch checkpoint restores its RNG states when its epoch starts
                state_t["rng.torch"], state_m["rng"]["numpy"], state_m["rng"]["python"]  # noqa: B018
            if not 0 <= p.epoch <= self.cfg.epochs or not 0 <= p.batch or p.step < 0:
                raise ValueError(f"position epoch {p.epoch}, batch {p.batch}, step {p.step} is out of range")
            p.rows = read_rows(self.s.csv_path)[:int(state_m["loss_rows"])]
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
        if self.ema is not None:
            tensors.update(ck.state_dict_to_tensors(self.ema.state_dict(), "ema."))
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
            seed_everything(mix_seed(cfg.seed, p.epoch, dist.rank))
        else:
            ck.set_rng_state(*rank_rng(self.state_t, self.state_m, dist.rank))
        self.sampler.set_epoch(p.epoch, p.batch * self.s.per_rank)
        self.loader_gen.manual_seed(mix_seed(cfg.seed, p.epoch, 1 + dist.rank))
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
        batch = to_device(kind, batch, self.device, gives_encoded(self.s.train_set))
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
        if self.ema is not None:
            self.ema.update_parameters(self.model)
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
            write_rows(self.s.csv_path, p.rows)
        log.info("epoch %d step %d loss %.5f", p.epoch + 1, p.step, p.rows[-1]["train_loss"])

    def _end_epoch(self) -> None:
        """The end of an epoch: the scheduler's step, the test loss, the epoch row, ``last.ckpt``."""
        cfg, dist, p = self.cfg, self.dist, self.pos
        tot = dist.all_sum([p.acc["epoch_sum"], p.acc["epoch_n"]])
        self.train_loss = tot[0] / max(tot[1], 1)
        self.sched.step()
        p.epoch += 1
        p.batch = 0
        self.last_eval = evaluate(self.s.kind, self.net if self.ema is None else self.ema.module, self.test_loader,
                                  cfg, self.device, dist) \
            if self.test_loader is not None else {}
        p.rows.append({"scope": "epoch", "epoch": p.epoch, "step": p.step, "lr": self.lr_now,
                       "train_loss": self.train_loss, "test_loss": self.last_eval.get("test_loss", ""),
                       "test_masked_l1": self.last_eval.get("test_masked_l1", ""),
                       "seconds": round(self.seconds(), 3)})
        p.acc = {"epoch_sum": 0.0, "epoch_n": 0, "log_sum": p.acc["log_sum"], "log_n": p.acc["log_n"]}
        if dist.main:
            write_rows(self.s.csv_path, p.rows)
        self.save_last(p.epoch, 0)
        log.info("epoch %d/%d step %d lr %.3g train %.5f%s", p.epoch, cfg.epochs, p.step, self.lr_now,
                 self.train_loss, "".join(f" {k} {v:.5f}" for k, v in self.last_eval.items()))

    def _finish(self, finished: bool) -> dict:
        """Write ``model.ckpt`` when the run is finished (rank 0); the summary of :func:`train`."""
        s, p = self.s, self.pos
        model_path = None
        if finished and self.dist.main:
            model_path = s.out / "model.ckpt"
            final = self.model if self.ema is None else self.ema.module
            ck.save_checkpoint(model_path, ck.state_dict_to_tensors(final.state_dict(), "model."),
                               {"kind": s.kind, "net": s.spec, "resolution": list(s.resolution),
                                "epoch": p.epoch, "step": p.step,
                                "config": dataclasses.asdict(s.cfg) | {"betas": list(s.cfg.betas)},
                                "data": s.data_desc, "data_manifest_sha256": s.manifest_sha})
        self.dist.barrier()
        return {"run": str(s.out), "kind": s.kind, "finished": finished, "epochs_done": p.epoch, "step": p.step,
                "train_loss": self.train_loss, **self.last_eval, "seconds": self.seconds(),
                "model": str(model_path) if model_path else None}
