"""``python -m recon train coord|mdcn|mtdcn``: train the 2D-3D net, MDCN or MTDCN.

The command line of :func:`recon.train.loop.train` (run folders, resuming, DDP: see
:mod:`recon.train`).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass

from common.errors import ArgumentParser, run_command, setup_logging
from common.files import check_folder, check_writable
from common.options import add_options, from_args, option
from recon.device import resolve_device
from recon.nets import NET_SIZES
from recon.train.config import KINDS, NET_SPEC_RANGES, TrainConfig
from recon.train.loop import train


@dataclass(kw_only=True)
class TrainCommand:
    """The options of ``python -m recon train`` besides the :class:`~recon.train.config.TrainConfig` ones."""

    kind: str = option(positional=True, choices=KINDS,
                       help="coord: the 2D-3D net; mdcn / mtdcn: the completion nets")
    data: str = option(help="dataset folder (manifest.yaml + shards)")
    out: str = option(help="run folder")
    n_down: int | None = option(None, range=NET_SPEC_RANGES["n_down"], unit="layers", default_text="the preset's",
                                help="override the net's number of down layers")
    base: int | None = option(None, range=NET_SPEC_RANGES["base"], unit="channels", default_text="the preset's",
                              help="override the net's first-level channels")

    def net_size(self, preset: str) -> dict | None:
        """``TrainConfig.net_size``: the preset's net with ``n_down`` / ``base`` replaced (None: neither given)."""
        if self.n_down is None and self.base is None:
            return None
        size = dict(NET_SIZES[preset])
        for key in ("n_down", "base"):
            if getattr(self, key) is not None:
                size[key] = getattr(self, key)
        return size


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="python -m recon train", description=__doc__.split("\n\n")[0])
    add_options(p, TrainCommand)
    add_options(p.add_argument_group("training settings (recon.train.config.TrainConfig)"), TrainConfig)
    return p


def main(argv=None) -> int:
    """Entry point of ``python -m recon train``: expected failures are one line, exit status 2
    (:func:`common.errors.run_command`)."""
    return run_command(_main, argv)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    command = from_args(TrainCommand, args)
    cfg = from_args(TrainConfig, args)
    cfg.net_size = command.net_size(cfg.preset)
    setup_logging(logging.WARNING if cfg.quiet else logging.INFO)
    resolve_device(cfg.device, "--device")  # checked here; the run keeps the name (config.json)
    check_folder(command.data, what="data folder")
    check_writable(command.out)
    res = train(command.kind, command.data, command.out, cfg)
    print(json.dumps(res, indent=2))
    return 0
