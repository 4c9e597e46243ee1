"""Which device training runs on: ``cpu`` or ``cuda``, chosen once for a whole reproduction.

The command line's ``--device {cpu,cuda,auto}`` is resolved here (``auto``: a GPU where torch
sees one) and handed to every process that executes runs through the environment variable
``CNAP_DEVICE``: set for the call, inherited by local workers, passed to Ray workers in their
runtime environment. Code that trains reads :func:`current_device`. This module imports torch only
to ask for a GPU, so the command line can check a value before it loads anything heavy.
"""

from __future__ import annotations

import contextlib
import os

DEVICES = ("cpu", "cuda", "auto")
"""what ``--device`` accepts"""
DEVICE_ENV = "CNAP_DEVICE"
"""the environment variable that tells a process which device its runs use"""


class DeviceError(ValueError):
    """A device that is not one of :data:`DEVICES`, or ``cuda`` where there is no GPU."""


def check_device(name: str, what: str = "--device") -> str:
    """``name`` if it is one of :data:`DEVICES`, else a :class:`DeviceError` naming ``what``."""
    if name not in DEVICES:
        raise DeviceError(f"{what} must be one of {list(DEVICES)}, got {name!r}")
    return name


def resolve_device(name: str, what: str = "--device", *, gpus: int | None = None) -> str:
    """``'cpu'`` or ``'cuda'``: ``name`` checked, ``'auto'`` made ``'cuda'`` where a GPU is there.

    ``gpus`` is how many GPUs the runs can use (default: whether torch sees one in this process;
    a Ray driver passes its cluster's count). ``'cuda'`` with none is a :class:`DeviceError`.
    """
    check_device(name, what)
    if name == "cpu":
        return "cpu"  # no torch import: the common case stays light
    reason = "the Ray cluster has none"
    if gpus is None:
        import torch

        gpus, reason = int(torch.cuda.is_available()), "torch sees none here (torch.cuda.is_available() is False)"
    if gpus > 0:
        return "cuda"
    if name == "auto":
        return "cpu"
    raise DeviceError(f"{what} 'cuda' needs a CUDA GPU, and {reason}; use {what} cpu, or auto to take a GPU only where there is one")


def current_device() -> str:
    """The device this process's runs use: ``CNAP_DEVICE`` resolved (``cpu`` when unset)."""
    return resolve_device(os.environ.get(DEVICE_ENV, "cpu"), f"environment variable {DEVICE_ENV}")


@contextlib.contextmanager
def device_environment(device: str):
    """Set ``CNAP_DEVICE`` to ``device`` for the block (so child processes inherit it), then restore."""
    before = os.environ.get(DEVICE_ENV)
    os.environ[DEVICE_ENV] = device
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(DEVICE_ENV, None)
        else:
            os.environ[DEVICE_ENV] = before
