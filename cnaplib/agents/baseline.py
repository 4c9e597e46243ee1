"""The PPO baseline of section 4.2: the Encoder and linear Policy and Value heads on z."""

from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.distributions import Distribution

from ..checks import check_positive_int
from ..distributions import factorised_categorical
from ..threads import torch_threads
from .actions import action_nvec
from .encoder import EMBEDDING_DIM, HIDDEN_DIM, ConvEncoder, Encoder, layer_init


def _as_obs(obs, name: str = "obs") -> torch.Tensor:
    """Observations as a float32 tensor; ValueError naming ``name`` if any is NaN or infinite.

    One ``isfinite(...).all()`` per call, in numpy for a float32 array (a rollout's observations:
    5x cheaper than in torch); the tensor itself is what ``torch.as_tensor`` gives.
    """
    if isinstance(obs, np.ndarray) and obs.dtype == np.float32:
        if not np.isfinite(obs).all():
            raise ValueError(_non_finite_message(name, torch.as_tensor(obs)))
        return torch.as_tensor(obs)
    if isinstance(obs, torch.Tensor) and obs.dtype == torch.float32 and obs.device.type == "cpu" and not obs.requires_grad:
        if not np.isfinite(obs.numpy()).all():  # the same check on the same memory, in numpy
            raise ValueError(_non_finite_message(name, obs))
        return obs
    x = torch.as_tensor(obs, dtype=torch.float32)
    if not bool(torch.isfinite(x).all()):
        raise ValueError(_non_finite_message(name, x))
    return x


def _non_finite_message(name: str, x: torch.Tensor) -> str:
    bad = ~torch.isfinite(x)
    where = tuple(int(i) for i in torch.nonzero(bad)[0]) if x.dim() else ()
    index = f"[{', '.join(map(str, where))}]" if where else ""
    return (
        f"{name} must be finite (no NaN or inf, as float32), got {int(bad.sum())} non-finite "
        f"value(s) in a tensor of shape {tuple(x.shape)}, first {name}{index} = {x[where].item()}"
    )


@contextmanager
def _seeded(seed: int, stream: int):
    """Torch's global generator seeded from (seed, stream) inside, left as it was outside.

    One thread inside, so the initial weights do not depend on the caller's thread count.
    """
    with torch.random.fork_rng(devices=[]), torch_threads(1):
        torch.manual_seed(int(np.random.SeedSequence([seed, stream]).generate_state(1)[0]))
        yield


class PPOBaseline(nn.Module):
    """Encoder + linear Policy and Value heads on z (section 4.2's PPO baseline).

    ``n_actions``: an int for a Discrete action space, or the ``nvec`` of a MultiDiscrete one
    (one bin count per action dimension, section 3.4.2.1): the policy layer then emits
    ``sum(nvec)`` logits, read as a factorised joint policy (:func:`factorised_categorical`).
    ``encoder_shape``: (C, H, W) of image-like observations for a :class:`ConvEncoder` instead of
    the MLP :class:`Encoder` (``obs_dim`` must be C * H * W).
    """

    def __init__(self, obs_dim: int, n_actions: int | Sequence[int], *, embedding_dim: int = EMBEDDING_DIM, hidden_dim: int = HIDDEN_DIM, encoder_shape: Sequence[int] | None = None, seed: int = 0, _head_dim: int | None = None):
        super().__init__()
        self.obs_dim = check_positive_int("obs_dim", obs_dim)
        self.nvec = action_nvec(n_actions)
        self.n_actions = sum(self.nvec)  # policy logits: one per action (Discrete) or per bin (MultiDiscrete)
        self.seed = seed
        head_dim = embedding_dim if _head_dim is None else _head_dim
        if encoder_shape is not None and math.prod(encoder_shape) != self.obs_dim:
            raise ValueError(f"encoder_shape={tuple(encoder_shape)} must hold obs_dim={obs_dim} values")
        with _seeded(seed, 0):
            if encoder_shape is None:
                self.encoder = Encoder(obs_dim, hidden_dim, embedding_dim)
            else:
                self.encoder = ConvEncoder(encoder_shape, embedding_dim)
            self.policy = layer_init(nn.Linear(head_dim, self.n_actions), std=0.01)
            self.value = layer_init(nn.Linear(head_dim, 1), std=1.0)

    def features(self, z: torch.Tensor) -> torch.Tensor:
        """What the heads read: z itself (B, k)."""
        return z

    def policy_and_value(self, obs) -> tuple[Distribution, torch.Tensor]:
        """The action distribution and the value estimate (B,) of observations (B, obs_dim).

        A Categorical over the actions (Discrete), or one per action dimension, independent
        (MultiDiscrete: samples (B, D), log-probabilities and entropies summed over dimensions).
        """
        x = self.features(self.encoder(_as_obs(obs)))
        return factorised_categorical(self.policy(x), self.nvec), self.value(x).squeeze(-1)

    def auxiliary_loss(self, obs, actions, next_obs) -> torch.Tensor | None:
        return None

    def on_rollout(self, obs, actions, next_obs) -> None:
        pass
