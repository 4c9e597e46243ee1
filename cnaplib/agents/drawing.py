"""One observation's latent tree, flattened into arrays for drawing (chapter 3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .baseline import _as_obs
from .xlvin import XLVIN


@dataclass
class LatentTree:
    """The latent tree of one observation; nodes level by level (root first), N = 1 + W + ... + W^t."""

    z: np.ndarray  # (N, k) embeddings: the root's z(s), then z + T(z, a) down the tree
    h: np.ndarray  # (N, H) executor embeddings after the leaves-up pass (leaves: input layer only)
    parent: np.ndarray  # (N,) index of the parent node, -1 at the root
    action: np.ndarray  # (N,) index into ``actions`` of the edge from the parent, -1 at the root
    depth: np.ndarray  # (N,) level of the node, 0 at the root
    actions: np.ndarray  # (W,) or (W, D): the actions expanded at every node
    output: np.ndarray  # (k,) the executor's output X(s) at the root

    @property
    def n_nodes(self) -> int:
        return len(self.parent)


@torch.no_grad()
def latent_tree(agent: XLVIN, obs) -> LatentTree:
    """The tree ``agent`` builds for a single observation (obs_dim,), as flat arrays."""
    if not isinstance(agent, XLVIN):
        raise ValueError(f"agent must be an XLVIN agent (the baseline builds no tree), got {type(agent).__name__}")
    obs = _as_obs(obs).reshape(1, agent.obs_dim)
    output, levels, h = agent.plan(agent.encoder(obs), return_tree=True)
    w = agent.width
    sizes = [w**level for level in range(agent.depth + 1)]
    starts = np.cumsum([0] + sizes[:-1])
    index = [np.arange(n) for n in sizes]
    parent = np.concatenate([[-1]] + [starts[level - 1] + index[level] // w for level in range(1, len(sizes))])
    action = np.concatenate([[-1]] + [index[level] % w for level in range(1, len(sizes))])
    depth = np.concatenate([np.full(n, level) for level, n in enumerate(sizes)])
    return LatentTree(
        z=torch.cat(levels, dim=1)[0].cpu().numpy(),
        h=torch.cat(h, dim=1)[0].cpu().numpy(),
        parent=parent.astype(np.int64),
        action=action.astype(np.int64),
        depth=depth.astype(np.int64),
        actions=agent.tree_actions.cpu().numpy(),
        output=output[0].cpu().numpy(),
    )
