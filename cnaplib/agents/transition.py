"""The Transition model z' = z + T(z, a), its contrastive TransE loss (eq. 3.3.1-3.3.3) and the
replay buffer the negatives come from."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from .actions import check_nvec
from .encoder import HIDDEN_DIM


class Transition(nn.Module):
    """T: R^k x A -> R^k, predicts z' - z (eq. 3.3.1) from [z, one-hot a].

    Linear -> ReLU -> Linear -> LayerNorm -> ReLU -> Linear: LayerNorm sits before the output
    layer (eq. 3.3.2), where the original XLVIN code puts it. The first layer on the concatenation
    ``[z, a]`` is written as ``W_z z + W_a a + b``, the same linear map, so that z of shape
    ``(..., 1, k)`` and the W expanded actions ``(W, F)`` broadcast to ``(..., W, k)`` without
    copying z once per action.
    """

    def __init__(self, embedding_dim: int, nvec: Sequence[int], hidden_dim: int = HIDDEN_DIM):
        super().__init__()
        self.nvec = check_nvec(nvec)
        self.state_in = nn.Linear(embedding_dim, hidden_dim)
        self.action_in = nn.Linear(sum(self.nvec), hidden_dim, bias=False)
        self.net = nn.Sequential(
            nn.ReLU(),
            nn.Linear(hidden_dim, hidden_dim),
            nn.LayerNorm(hidden_dim),
            nn.ReLU(),
            nn.Linear(hidden_dim, embedding_dim),
        )

    def forward(self, z: torch.Tensor, action_features: torch.Tensor) -> torch.Tensor:
        """z (..., k) and one-hot actions (..., F), broadcastable -> the predicted z' - z."""
        return self.out(self.hidden(z, action_features))

    def hidden(self, z: torch.Tensor, action_features: torch.Tensor) -> torch.Tensor:
        """Everything before the output layer: ``T(z, a) = out(hidden(z, a))``, (..., hidden_dim)."""
        relu, linear, norm, _, _ = self.net  # (slicing the Sequential would build a new one per call)
        return torch.relu(norm(linear(relu(self.state_in(z) + self.action_in(action_features)))))

    @property
    def out(self) -> nn.Linear:
        """The output layer, a linear map (what lets the leaves stay implicit: :class:`ImplicitLeaves`)."""
        return self.net[-1]


def transe_loss(z_pred_next: torch.Tensor, z_next: torch.Tensor, z_negative: torch.Tensor, hinge: float = 1.0) -> torch.Tensor:
    """Contrastive TransE loss (eq. 3.3.3), averaged over the batch.

    ``d(z + T(z, a), z') + max(0, hinge - d(z(s~), z'))`` with d the squared L2 distance;
    ``z_pred_next = z + T(z, a)``, all three (B, k).
    """
    if not hinge > 0:
        raise ValueError(f"hinge must be positive, got {hinge!r}")
    positive = (z_pred_next - z_next).pow(2).sum(-1)  # (B,)
    negative = torch.relu(hinge - (z_negative - z_next).pow(2).sum(-1))  # (B,)
    return (positive + negative).mean()


class ReplayBuffer:
    """The observations an agent has seen (a ring of fixed capacity), to draw TransE negatives from.

    Negatives are drawn uniformly, with replacement, by a generator of its own.
    """

    def __init__(self, obs_dim: int, capacity: int = 50_000, seed: int = 0):
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        self.data = torch.zeros(capacity, obs_dim)  # (capacity, obs_dim)
        self.capacity = capacity
        self.size = 0
        self.position = 0  # where the next observation goes
        self.generator = torch.Generator().manual_seed(seed)

    def __len__(self) -> int:
        return self.size

    def add(self, obs: torch.Tensor) -> None:
        """Store observations (N, obs_dim); beyond capacity the oldest are overwritten."""
        obs = torch.as_tensor(obs, dtype=torch.float32).reshape(-1, self.data.shape[1])[-self.capacity :]
        idx = (self.position + torch.arange(len(obs))) % self.capacity
        self.data[idx] = obs.cpu()
        self.position = (self.position + len(obs)) % self.capacity
        self.size = min(self.size + len(obs), self.capacity)

    def sample(self, n: int) -> torch.Tensor:
        """n observations drawn uniformly from those stored: (n, obs_dim)."""
        if self.size == 0:
            raise ValueError("the replay buffer is empty: add observations before sampling")
        return self.data[torch.randint(self.size, (n,), generator=self.generator)]
