"""The torch device of every recon command and function: one option (:func:`device_option`,
``--device``) and one resolver (:func:`resolve_device`: ``auto``, ``cpu``, ``cuda``, ``cuda:N``).

torch is imported when a name is resolved, not with this module, so that the pipelines can
declare and check the option without loading torch.
"""

from __future__ import annotations

from common.errors import InputError
from common.options import option

#: what ``--device`` accepts, as its help and error lines say it
DEVICE_NAMES = "auto, cpu, cuda or cuda:N"


def device_option(default: str = "cpu", help: str = "torch device"):
    """The ``--device`` field of an options dataclass (``help``: what the device is for), read
    with :func:`resolve_device`."""
    return option(default, help=f"{help}: auto (cuda when available), cpu, cuda or cuda:N")


def resolve_device(device, culprit: str = "device"):
    """The ``torch.device`` of ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``,
    ``"cuda:N"``, or a torch device (returned as it is).

    Raises :class:`InputError` naming ``culprit`` (``--device`` for a command) for a name torch
    does not know or a CUDA device that is not there.
    """
    import torch

    if isinstance(device, torch.device):
        return device
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise InputError(culprit, f"unknown device {device!r} ({DEVICE_NAMES})") from None
    if dev.type == "cuda" and (not torch.cuda.is_available()
                               or (dev.index is not None and dev.index >= torch.cuda.device_count())):
        raise InputError(culprit, f"{device}: no such CUDA device here")
    if dev.type not in ("cpu", "cuda"):
        raise InputError(culprit, f"unsupported device {device!r} ({DEVICE_NAMES})")
    return dev
