"""Agents whose value function is its own network: PPO as Stable-Baselines3 and CleanRL build it,
and XLVIN with the value head taken off the shared trunk.

``ppo-separate`` is the MlpPolicy of Stable-Baselines3 (``ActorCriticPolicy`` with its default
``net_arch=dict(pi=[64, 64], vf=[64, 64])``, ``activation_fn=nn.Tanh``, ``ortho_init=True``) and
the agent of CleanRL's ``ppo.py``: an actor MLP and a critic MLP, each two hidden layers of 64
tanh units reading the observation, sharing nothing. Every layer is orthogonal with gain
sqrt(2) and zero bias, except the last: gain 0.01 for the policy logits (a near-uniform first
policy) and 1.0 for the value. The policy and value losses then train disjoint parameters: the
value loss cannot pull the actor's features towards predicting returns, as it does in
:class:`~cnaplib.agents.PPOBaseline`, whose two heads read one encoder.

``xlvin-r-separate`` and ``xlvin-b-separate`` give XLVIN the same change: the policy head still
reads ``[z, X]`` (encoder, transition and planner as in XLVIN, with the same initial weights for
one seed), and the value comes from a critic of the same shape as ``ppo-separate``'s, on the
observation. Beside ``ppo-separate``, only the planner and what comes with it (the encoder, the
TransE loss) differ. One difference from SB3 remains: our Adam has eps 1e-8, SB3's and
CleanRL's 1e-5 (:func:`cnaplib.ppo.make_optimizer` is shared by every agent).
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn
from torch.distributions import Distribution

from ..checks import check_positive_int
from ..distributions import factorised_categorical
from .actions import action_nvec
from .baseline import _as_obs, _seeded
from .encoder import HIDDEN_DIM, layer_init
from .xlvin import XLVIN

CRITIC_STREAM = 2
"""the random stream (``_seeded(seed, CRITIC_STREAM)``) the critic is drawn from: XLVIN draws its
encoder and heads from stream 0 and its transition from stream 1, which a critic must not shift"""


def tanh_mlp(in_dim: int, hidden_dim: int = HIDDEN_DIM) -> nn.Sequential:
    """Two hidden layers of ``hidden_dim`` tanh units, orthogonal init with gain sqrt(2), as SB3's
    ``MlpExtractor`` (the output layer is the caller's)."""
    return nn.Sequential(
        layer_init(nn.Linear(in_dim, hidden_dim), std=math.sqrt(2)),
        nn.Tanh(),
        layer_init(nn.Linear(hidden_dim, hidden_dim), std=math.sqrt(2)),
        nn.Tanh(),
    )


class Critic(nn.Module):
    """V(s): a tanh MLP on the observation and a linear output of gain 1.0 (SB3's value net)."""

    def __init__(self, obs_dim: int, hidden_dim: int = HIDDEN_DIM):
        super().__init__()
        self.trunk = tanh_mlp(check_positive_int("obs_dim", obs_dim), check_positive_int("hidden_dim", hidden_dim))
        self.out = layer_init(nn.Linear(hidden_dim, 1), std=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.ndim > 2:
            obs = obs.flatten(1)
        return self.out(self.trunk(obs)).squeeze(-1)  # (B,)


class SeparatePPO(nn.Module):
    """PPO with separate actor and critic MLPs on the observation (``ppo-separate``).

    ``n_actions``: an int (Discrete) or the ``nvec`` of a MultiDiscrete space, whose ``sum(nvec)``
    logits are read as a factorised joint policy, as SB3's ``MultiCategoricalDistribution``.
    ``hidden_dim``: the width of both MLPs' two hidden layers (SB3's default 64).
    """

    def __init__(self, obs_dim: int, n_actions: int | Sequence[int], *, hidden_dim: int = HIDDEN_DIM, seed: int = 0):
        super().__init__()
        self.obs_dim = check_positive_int("obs_dim", obs_dim)
        self.nvec = action_nvec(n_actions)
        self.n_actions = sum(self.nvec)
        self.seed = seed
        check_positive_int("hidden_dim", hidden_dim)
        with _seeded(seed, 0):
            self.actor = tanh_mlp(obs_dim, hidden_dim)
            self.policy = layer_init(nn.Linear(hidden_dim, self.n_actions), std=0.01)
        with _seeded(seed, CRITIC_STREAM):
            self.critic = Critic(obs_dim, hidden_dim)

    def policy_and_value(self, obs) -> tuple[Distribution, torch.Tensor]:
        """The action distribution and the value estimate (B,) of observations (B, obs_dim)."""
        obs = _as_obs(obs)
        flat = obs.flatten(1) if obs.ndim > 2 else obs
        return factorised_categorical(self.policy(self.actor(flat)), self.nvec), self.critic(obs)

    def auxiliary_loss(self, obs, actions, next_obs) -> torch.Tensor | None:
        return None

    def on_rollout(self, obs, actions, next_obs) -> None:
        pass


class SeparateXLVIN(XLVIN):
    """XLVIN whose value comes from its own :class:`Critic` on the observation, not off [z, X].

    Arguments as :class:`XLVIN`'s, with ``critic_hidden_dim`` the critic's width. The encoder,
    transition, planner and policy head are drawn exactly as XLVIN's for the same seed; XLVIN's
    linear value head is dropped, and the critic drawn from its own stream.
    """

    def __init__(self, obs_dim: int, n_actions: int | Sequence[int], executor_name: str = "erdos-renyi-20x8", depth: int = 1, *,
                 critic_hidden_dim: int = HIDDEN_DIM, seed: int = 0, **kwargs):
        super().__init__(obs_dim, n_actions, executor_name, depth, seed=seed, **kwargs)
        del self.value  # drawn by XLVIN's constructor (stream 0, last), so dropping it shifts nothing
        with _seeded(seed, CRITIC_STREAM):
            self.critic = Critic(self.obs_dim, critic_hidden_dim)

    def policy_and_value(self, obs) -> tuple[Distribution, torch.Tensor]:
        """The policy off [z, X] and the critic's value (B,) of the observations."""
        obs = _as_obs(obs)
        x = self.features(self.encoder(obs))
        return factorised_categorical(self.policy(x), self.nvec), self.critic(obs)



MAX_EPOCHS_PER_ROLLOUT = 5
"""``ppo-separate``'s one change to the dissertation's hyperparameters: at most 5 passes over a
rollout's batch (updates x epochs), as the dissertation gives Acrobot and MountainCar (one update of
5 epochs). CartPole's single rollout of about 360 transitions then gets 5 one-epoch updates instead
of 100: chosen on seeds 100-109, not the reported 0-4, against SB3 at its defaults at the same
budget (the search: :data:`cnaplib.experiments.ppo_reference.SEPARATE_SEARCH`). With 100 passes
the separate actor overfits the one batch (a seed collapses to an episode length of 9)."""


def separate_ppo_config(config):
    """``config`` (a :class:`cnaplib.ppo.PPOConfig`) with ``ppo-separate``'s hyperparameters: the
    same, but for at most :data:`MAX_EPOCHS_PER_ROLLOUT` passes over each rollout."""
    import dataclasses

    if config.updates_per_rollout * config.ppo_epochs <= MAX_EPOCHS_PER_ROLLOUT:
        return config
    return dataclasses.replace(config, updates_per_rollout=max(1, MAX_EPOCHS_PER_ROLLOUT // config.ppo_epochs))
