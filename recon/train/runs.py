"""Run folders (see :mod:`recon.train.loop` for what one holds): ``config.json`` and ``loss.csv``
written and read back, the checks of a run being resumed (:func:`read_state`), and a finished
run's net loaded (:func:`check_run`, :func:`load_run`)."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import os
from pathlib import Path

import torch
from torch import nn

from common.errors import InputError
from common.files import atomic_json, atomic_path, folder_lock, remove_temporaries
from common.options import marked
from recon.nets import build_net
from recon.train import checkpoint as ck
from recon.train.config import KINDS, NET_SPEC_RANGES, TrainConfig


#: meta of a ``last.ckpt`` that a resumed run reads
_STATE_KEYS = ("kind", "config", "epoch", "batch", "step", "elapsed", "accum", "loss_rows", "optimizer",
               "scheduler", "rng")


_CSV_FIELDS = ["scope", "epoch", "step", "lr", "train_loss", "test_loss", "test_masked_l1", "seconds"]


def file_sha256(path: Path) -> str | None:
    if not path.is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_rows(path: Path, rows: list[dict]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_CSV_FIELDS)
        w.writeheader()
        w.writerows(rows)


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


#: the settings younger than the run folder format: a run made before one was added had its default
_ADDED = ("ema",)


def _check_resume(stored: dict, kind: str, cfg: TrainConfig, path: Path) -> None:
    now = dataclasses.asdict(cfg)
    now["betas"] = list(cfg.betas)
    # a setting added after the run was made is the default it had then (e.g. ema: 0, off)
    added = {f.name: f.default for f in dataclasses.fields(TrainConfig) if f.name in _ADDED}
    old = {**added, **stored.get("config", {})}
    bad = [k for k in marked(TrainConfig, "resume_check") if json.dumps(old.get(k)) != json.dumps(now.get(k))]
    if stored.get("kind") != kind:
        bad.insert(0, "kind")
    if bad:
        detail = ", ".join(f"{k}: {old.get(k, stored.get(k))!r} -> {now.get(k, kind)!r}" for k in bad)
        raise InputError(path, f"was made with other settings ({detail}); "
                               "use the same settings to resume or --no-resume to start over")


def read_state(s: _Setup) -> tuple[dict, dict] | None:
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


def write_run_folder(s: _Setup, rows: list[dict], resuming: bool, hold: contextlib.ExitStack) -> None:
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
        write_rows(s.csv_path, rows)
    s.dist.barrier()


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
    written by :func:`recon.train.loop.train`) in eval mode on ``device``, and the checkpoint meta
    (``kind``, ``net`` (build_net arguments), ``epoch``, ``step``, ``config``, ...).

    Raises :class:`InputError` naming the run when it is missing (:func:`check_run`) or,
    with ``kind``, holds another kind of net; :class:`~recon.train.checkpoint.CheckpointError`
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
