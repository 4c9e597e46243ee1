"""What every benchmark writes beside its measurements: the command, settings and versions."""

import platform

import torch

from cnaplib import __version__
from cnaplib.io import atomic_write_json


def write_benchmark(path, command: str, settings: dict, **measurements) -> None:
    """Write one benchmark's results to ``path`` (atomically), with where and how they were measured."""
    atomic_write_json(path, {
        "command": command,
        "settings": settings,
        **measurements,
        "library_version": __version__,
        "torch_version": torch.__version__,
        "platform": platform.platform(),
    })
    print(f"written to {path}")
