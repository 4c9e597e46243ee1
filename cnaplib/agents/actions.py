"""Actions as the agents see them: one-hot per dimension (Discrete: nvec = [n]; MultiDiscrete:
nvec = [n_0, n_1, ...], a factorised joint action, section 3.4.2.1)."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from ..checks import check_positive_int


def check_nvec(nvec) -> tuple[int, ...]:
    """``nvec`` as a tuple of positive ints, or a ValueError naming it."""
    try:
        out = tuple(int(n) for n in nvec)
    except TypeError:
        raise ValueError(f"nvec must be a sequence of action counts, got {nvec!r}") from None
    if not out or any(n < 1 for n in out) or any(n != float(m) for n, m in zip(out, nvec)):
        raise ValueError(f"nvec must be a non-empty sequence of positive integers, got {nvec!r}")
    return out


def action_nvec(n_actions) -> tuple[int, ...]:
    """The ``nvec`` of an action space given as an int (Discrete), a sequence of bin counts
    (MultiDiscrete) or a gymnasium Discrete/MultiDiscrete space; ValueError otherwise."""
    from gymnasium import spaces

    if isinstance(n_actions, spaces.Discrete):
        return (int(n_actions.n),)
    if isinstance(n_actions, spaces.MultiDiscrete):
        return check_nvec(n_actions.nvec.reshape(-1))
    if isinstance(n_actions, spaces.Space):
        raise ValueError(f"n_actions must be a Discrete or MultiDiscrete space, got {n_actions}")
    if isinstance(n_actions, (int, np.integer)) and not isinstance(n_actions, bool):
        return (check_positive_int("n_actions", int(n_actions)),)
    try:
        return check_nvec(n_actions)
    except ValueError:
        raise ValueError(f"n_actions must be a positive int or a sequence of them (nvec), got {n_actions!r}") from None


def encode_actions(actions: torch.Tensor, nvec: Sequence[int]) -> torch.Tensor:
    """One-hot code of actions, one block per action dimension, concatenated: (..., sum(nvec)).

    Shapes follow gymnasium's samples: a Discrete space (``nvec = [n]``) has integer actions of
    shape ``(...)``; a MultiDiscrete space has ``(..., D)`` with ``D = len(nvec)``.
    """
    nvec = check_nvec(nvec)
    actions = torch.as_tensor(actions)
    if actions.is_floating_point():
        actions = actions.round()
    actions = actions.long()
    if len(nvec) == 1:
        actions = actions[..., None]
    elif actions.ndim == 0 or actions.shape[-1] != len(nvec):
        raise ValueError(f"actions must have a last dimension of len(nvec) = {len(nvec)}, got shape {tuple(actions.shape)}")
    high = torch.tensor(nvec, device=actions.device)
    if actions.numel() and bool(((actions < 0) | (actions >= high)).any()):
        raise ValueError(f"actions must lie in [0, nvec) per dimension with nvec={list(nvec)}, got {actions.unique().tolist()}")
    offsets = torch.tensor((0,) + nvec[:-1], device=actions.device).cumsum(0)  # (D,)
    out = torch.zeros(*actions.shape[:-1], sum(nvec), device=actions.device)
    return out.scatter_(-1, actions + offsets, 1.0)


def all_actions(nvec: Sequence[int]) -> torch.Tensor:
    """Every joint action: (n,) for Discrete, (prod(nvec), D) for MultiDiscrete, first dimension slowest."""
    nvec = check_nvec(nvec)
    if len(nvec) == 1:
        return torch.arange(nvec[0])
    grids = torch.meshgrid(*(torch.arange(n) for n in nvec), indexing="ij")
    return torch.stack([g.reshape(-1) for g in grids], dim=-1)
