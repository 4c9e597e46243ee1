"""The Encoder z: S -> R^k (section 3.3.1): an MLP, or convolutions for image-like observations."""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

EMBEDDING_DIM = 50
"""k, the size of a state embedding (appendix A.5.2)"""
HIDDEN_DIM = 64
"""hidden width of the Encoder and Transition MLPs (appendix A.5.2)"""


def layer_init(layer: nn.Linear, std: float = math.sqrt(2), bias: float = 0.0) -> nn.Linear:
    """Orthogonal weights, constant bias: the PPO initialisation (CleanRL's ``layer_init``)."""
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


class Encoder(nn.Module):
    """z: S -> R^k, a three-layer MLP with ReLU between the layers.

    Observations with several axes (a maze's (3, H, W) channels) are flattened first: a batch
    (B, *shape) becomes (B, prod(shape)) = (B, obs_dim).
    """

    def __init__(self, obs_dim: int, hidden_dim: int = HIDDEN_DIM, embedding_dim: int = EMBEDDING_DIM):
        super().__init__()
        self.net = nn.Sequential(
            layer_init(nn.Linear(obs_dim, hidden_dim)),
            nn.ReLU(),
            layer_init(nn.Linear(hidden_dim, hidden_dim)),
            nn.ReLU(),
            layer_init(nn.Linear(hidden_dim, embedding_dim)),
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.ndim > 2:
            obs = obs.flatten(1)
        return self.net(obs)  # (B, k)


class ConvEncoder(nn.Module):
    """z: S -> R^k for image-like observations (C, H, W), e.g. a maze's channels.

    Two 3x3 convolutions (32 channels, same padding, ReLU), then a linear layer to R^k: the
    convolutions see the same local pattern (agent next to goal, wall ahead) wherever it occurs,
    which an MLP on the flattened grid must learn once per cell. Flat observations (B, C*H*W), as
    the replay buffer stores them, are reshaped first.
    """

    def __init__(self, shape: Sequence[int], embedding_dim: int = EMBEDDING_DIM, channels: int = 32):
        super().__init__()
        if len(shape) != 3 or any(int(n) < 1 for n in shape):
            raise ValueError(f"encoder_shape must be (channels, height, width) of positive sizes, got {shape!r}")
        self.shape = tuple(int(n) for n in shape)
        c, h, w = self.shape
        self.net = nn.Sequential(
            nn.Conv2d(c, channels, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 3, padding=1),
            nn.ReLU(),
            nn.Flatten(),
            layer_init(nn.Linear(channels * h * w, embedding_dim)),
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs.reshape(-1, *self.shape))  # (B, k)
