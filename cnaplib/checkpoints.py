"""Checkpoints of a training run in progress: an interrupted run goes on where it stopped.

A million-step MuJoCo run takes up to an hour and a half here; killed near its end, it would start
again from zero. :func:`cnaplib.ppo.train` with ``checkpoint=PATH`` writes, between rollouts and at
most every ``checkpoint_every_s`` seconds, everything the rest of the run depends on: the agent's
parameters and the generators and replay buffers it holds, the optimiser, torch's and numpy's
global generators, the minibatch generator, the environments' physics and normaliser, the
observation to continue from, and the logs. Started again with the same PATH, the run continues
from there and ends with the same result, bit for bit, as a run never interrupted
(``tests/test_checkpoints.py``); the file is removed when the run finishes.

A checkpoint names what it belongs to (:func:`identity`: the library's fingerprint, the task,
the configuration, the seed and the agent's parameter shapes); one that belongs to something
else is set aside with a warning, never resumed from.

The runner gives each run it executes on this machine a path beside its result file,
``<run_id>.ckpt`` (:func:`checkpoint_at`, read by the experiments through :func:`current`); runs on
Ray execute elsewhere and get none. The files are ours, read back with ``weights_only=False``:
never load one from somewhere else.
"""

from __future__ import annotations

import contextlib
import io
import time
import warnings
from contextvars import ContextVar
from pathlib import Path
from typing import Iterator

import numpy as np
import torch
from torch import nn

from .io import atomic_write_bytes

CHECKPOINT_SUFFIX = ".ckpt"
"""a run's checkpoint file: ``<run_id>.ckpt`` beside where its result will be"""
DEFAULT_EVERY_S = 300.0
"""how often a run writes its checkpoint (seconds of wall time, at the next rollout's end)"""

_CURRENT: ContextVar[Path | None] = ContextVar("cnaplib_checkpoint", default=None)


class StaleCheckpointWarning(UserWarning):
    """A checkpoint that belongs to other code or another run was found and set aside."""


@contextlib.contextmanager
def checkpoint_at(path: str | Path | None) -> Iterator[None]:
    """Within the block, :func:`current` is ``path``: where the run being executed checkpoints."""
    token = _CURRENT.set(None if path is None else Path(path))
    try:
        yield
    finally:
        _CURRENT.reset(token)


def current() -> Path | None:
    """The checkpoint path of the run being executed here (None: it does not checkpoint)."""
    return _CURRENT.get()


def identity(agent: nn.Module, env_id: str, env_kwargs: dict, config_params: dict, seed: int) -> dict:
    """What a checkpoint must match to be resumed: the code, the task, the run and the agent's shape."""
    from .experiments.provenance import source_fingerprint

    shapes = {name: list(p.shape) for name, p in agent.state_dict().items()}
    return {"fingerprint": source_fingerprint(), "env_id": env_id, "env_kwargs": dict(env_kwargs),
            "config": dict(config_params), "seed": int(seed), "agent": type(agent).__name__, "shapes": shapes}


def _holders(agent: nn.Module) -> Iterator[tuple[str, object]]:
    """The generators and replay buffers the agent's modules hold outside their state_dict."""
    from .agents.transition import ReplayBuffer  # here: cnaplib.ppo imports this module, and agents are heavier

    for prefix, module in agent.named_modules():
        for attr, value in vars(module).items():
            if isinstance(value, (torch.Generator, ReplayBuffer)):
                yield f"{prefix}.{attr}" if prefix else attr, value


def agent_state(agent: nn.Module) -> dict:
    """The agent's parameters and buffers, and the state of every generator and replay buffer it holds."""
    held = {}
    for key, value in _holders(agent):
        if isinstance(value, torch.Generator):
            held[key] = value.get_state()
        else:
            held[key] = {"data": value.data[: value.size].clone(), "size": value.size, "position": value.position,
                         "generator": value.generator.get_state()}
    return {"parameters": {k: v.detach().clone() for k, v in agent.state_dict().items()}, "held": held}


def load_agent_state(agent: nn.Module, state: dict) -> None:
    """Put :func:`agent_state` back into an agent built the same way."""
    agent.load_state_dict(state["parameters"])
    holders = dict(_holders(agent))
    if set(holders) != set(state["held"]):
        raise ValueError(f"the checkpoint holds {sorted(state['held'])}, the agent {sorted(holders)}: not the same agent")
    for key, value in holders.items():
        saved = state["held"][key]
        if isinstance(value, torch.Generator):
            value.set_state(saved)
        else:
            value.data[: saved["size"]] = saved["data"]
            value.size, value.position = saved["size"], saved["position"]
            value.generator.set_state(saved["generator"])


def global_rng_state() -> dict:
    """torch's and numpy's global generators (actions are sampled from torch's)."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state()}


def set_global_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])


def save(path: Path, payload: dict) -> None:
    """Write a checkpoint atomically: a reader finds the previous one or this one, whole."""
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load(path: Path, expected: dict) -> dict | None:
    """The checkpoint at ``path`` if there is one and it belongs to ``expected`` (:func:`identity`);
    one that does not is renamed to ``*.stale`` with a :class:`StaleCheckpointWarning`."""
    if path is None or not path.exists():
        return None
    try:
        payload = torch.load(path, weights_only=False)  # our own file, written by save
        found = payload.get("identity")
    except Exception as err:  # a file cut short or not ours: nothing to resume from
        payload, found = None, f"unreadable ({type(err).__name__}: {err})"
    if found == expected:
        return payload
    stale = path.with_suffix(path.suffix + ".stale")
    path.replace(stale)
    differs = sorted(k for k in expected if not isinstance(found, dict) or found.get(k) != expected[k])
    warnings.warn(f"checkpoint {path} belongs to another run or other code (differs in: {', '.join(differs) or found}); "
                  f"starting the run from its beginning (the old file is now {stale.name})", StaleCheckpointWarning, stacklevel=2)
    return None


class Every:
    """True at most once per ``seconds`` of wall time: when to write the next checkpoint."""

    def __init__(self, seconds: float):
        if not seconds >= 0:
            raise ValueError(f"checkpoint_every_s must be >= 0 seconds, got {seconds!r}")
        self.seconds, self._last = float(seconds), time.monotonic()

    def due(self) -> bool:
        now = time.monotonic()
        if now - self._last >= self.seconds:
            self._last = now
            return True
        return False


__all__ = ["CHECKPOINT_SUFFIX", "DEFAULT_EVERY_S", "Every", "StaleCheckpointWarning", "agent_state", "checkpoint_at",
           "current", "global_rng_state", "identity", "load", "load_agent_state", "save", "set_global_rng_state"]
