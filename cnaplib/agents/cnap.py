"""CNAP with neighbour sampling (sections 3.4.2 and 4.4): XLVIN whose latent tree expands K
sampled joint actions per node instead of all N^D.

Each node of the tree draws its own K children from a :mod:`neighbour sampler
<cnaplib.agents.samplers>`, so the children's actions, and hence the edges' features, differ from
node to node: the tree is grown by :func:`~cnaplib.agents.tree.expand_sampled_tree` and read by
:meth:`~cnaplib.agents.tree.TreeExecutor.forward_sampled`. A fresh tree is drawn at every forward
pass, in rollouts and in PPO updates alike, as in the original code; the draws come from a
generator of the agent's own, so one seed gives one run. ``sampler="expand-all"`` is XLVIN's full
tree (every joint action at every node), refused where N^D exceeds :data:`MAX_TREE_WIDTH`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from ..checks import check_positive_int
from .actions import action_nvec
from .baseline import _seeded
from .samplers import LEARNT, check_sampler, make_sampler
from .tree import ImplicitLeaves, expand_sampled_tree
from .xlvin import MAX_TREE_WIDTH, XLVIN

N_NEIGHBOURS = 10
"""K, the children per node (the original code's default)"""


class CNAP(XLVIN):
    """XLVIN on ``MultiDiscrete([N] * D)`` whose nodes expand K children drawn by ``sampler``.

    ``sampler``: one of :data:`cnaplib.agents.samplers.SAMPLERS`; ``n_neighbours``: K;
    ``train_sampler``: give a learnt sampler its training signal (False: the original's
    untrained heads). Other keyword arguments go to :class:`XLVIN`.
    """

    def __init__(self, obs_dim: int, n_actions: Sequence[int], executor_name: str = "erdos-renyi-mujoco", depth: int = 1, *,
                 sampler: str = "manual-gaussian", n_neighbours: int = N_NEIGHBOURS, train_sampler: bool = True,
                 seed: int = 0, **kwargs):
        nvec = action_nvec(n_actions)
        self.sampler_name = check_sampler(sampler)
        k = check_positive_int("n_neighbours", n_neighbours)
        if len(set(nvec)) != 1:
            raise ValueError(f"n_actions must have the same number of bins in every dimension for CNAP's samplers, got {list(nvec)}")
        n_bins, n_dims = nvec[0], len(nvec)
        if n_bins < 2:
            raise ValueError(f"n_actions must have at least 2 bins per dimension, got {list(nvec)}")
        if sampler == "expand-all":
            if n_bins**n_dims > MAX_TREE_WIDTH:
                raise ValueError(
                    f"sampler='expand-all' with {n_dims} dimensions of {n_bins} bins expands {n_bins}^{n_dims} = "
                    f"{n_bins ** n_dims} children per node, more than the limit MAX_TREE_WIDTH={MAX_TREE_WIDTH}: use a sampler"
                )
            tree_actions = None
        else:
            tree_actions = torch.zeros((k, n_dims), dtype=torch.long)  # a placeholder of width K: children are drawn
        super().__init__(obs_dim, nvec, executor_name, depth, tree_actions=tree_actions, seed=seed, **kwargs)
        self.n_neighbours = self.width
        self.sampler = None
        if sampler != "expand-all":
            with _seeded(seed, 2):
                self.sampler = make_sampler(sampler, embedding_dim=self.encoder_dim, n_dims=n_dims, n_bins=n_bins, k=k,
                                            policy=self.policy, train=train_sampler)
        self.train_sampler = bool(train_sampler) and sampler in LEARNT
        self._compiled_leaves = None  # see compile_planning
        self._offsets = torch.arange(n_dims) * n_bins  # where each dimension's one-hot block starts
        self._n_codes = n_bins * n_dims
        self.sample_generator = torch.Generator().manual_seed(int(np.random.SeedSequence([seed, 3]).generate_state(1)[0]))

    @property
    def encoder_dim(self) -> int:
        """k, the width of a node's embedding."""
        return self.value.in_features // 2

    def draw(self, parents: torch.Tensor) -> torch.Tensor:
        """K children's actions for every node: (B, P, k) -> (B, P, K, D)."""
        return self.sampler(parents, self.sample_generator)

    def plan(self, z: torch.Tensor, actions: torch.Tensor | None = None, *, return_tree: bool = False):
        """X(z) (B, k) on a freshly sampled tree (XLVIN's full tree for expand-all, or given ``actions``).

        With ``return_tree``: (X, the levels of z, the levels of executor embeddings, the drawn
        actions per level ``[(B, K^l, K, D)]``).
        """
        if self.sampler is None or actions is not None:
            return super().plan(z, actions, return_tree=return_tree)
        if return_tree:
            levels, features, drawn = expand_sampled_tree(z, self.transition, self.draw, self._encode, self.depth)
            out, h = self.executor.forward_sampled(levels, features, return_nodes=True)
            return out, levels, h, drawn
        # The leaves stay implicit (ImplicitLeaves: one matmul for their messages instead of building
        # them, mapping them and sending); the draws come in the same order as in the full tree.
        levels, features, _ = expand_sampled_tree(z, self.transition, self.draw, self._encode, self.depth - 1)
        with torch.no_grad():
            drawn = self.draw(levels[-1])
        if self._compiled_leaves is not None and self.depth == 1 and len(z) == 1 and not torch.is_grad_enabled():
            return self._compiled_leaves(z, drawn)
        return self._plan_leaves(levels, features, drawn)

    def _plan_leaves(self, levels: list[torch.Tensor], features: list[torch.Tensor], drawn: torch.Tensor) -> torch.Tensor:
        """X given the tree down to the leaves' parents and the leaves' drawn actions."""
        parents = levels[-1]
        features = [*features, self._encode(drawn)]
        leaves = ImplicitLeaves(parents, self.transition.hidden(parents[:, :, None, :], features[-1]), self.transition.out)
        return self.executor.forward_sampled(levels, features, leaves=leaves)

    def _plan_one_step(self, z: torch.Tensor, drawn: torch.Tensor) -> torch.Tensor:
        return self._plan_leaves([z[:, None, :]], [], drawn)

    def compile_planning(self) -> None:
        """Compile the planner for single observations without gradient: a rollout's steps.

        Sampled one-step trees (the MuJoCo experiments) compile everything after the draw (which
        stays eager: it reads the agent's generator), for batches of one, where the cost is the
        number of operations, not their size: 0.54 -> 0.35 ms per forward pass on HalfCheetah
        here. The compiled planner computes the same function to float rounding (tested);
        batches of other sizes (evaluations, PPO updates) stay eager, so no shape recompiles.
        Deeper or full trees compile as XLVIN's do.
        """
        if self.sampler is None or self.depth != 1:
            return super().compile_planning()
        self._compiled_leaves = torch.compile(self._plan_one_step, dynamic=False)

    def _encode(self, actions: torch.Tensor) -> torch.Tensor:
        """One-hot codes (..., D) -> (..., N * D) of drawn actions, which are in range by construction:
        :func:`cnaplib.agents.encode_actions` without its checks (a third of the ops)."""
        offsets = self._offsets.to(actions.device)
        return torch.zeros((*actions.shape[:-1], self._n_codes), device=actions.device).scatter_(-1, actions + offsets, 1.0)

    def auxiliary_loss(self, obs, actions, next_obs) -> torch.Tensor:
        """TransE (as XLVIN's), plus a learnt sampler's loss on the actions taken at the root."""
        loss, z = self._transe_and_z(obs, actions, next_obs)
        if self.train_sampler:
            loss = loss + self.sampler.loss(z, torch.as_tensor(actions, device=z.device).long())
        return loss
