"""XLVIN (section 3.3): the baseline's heads on [z, X], X the root of a latent tree planned by a
frozen pretrained executor; Encoder and Transition also trained with TransE."""

from __future__ import annotations

import math
from typing import Sequence

import torch

from ..checks import check_positive_int
from ..executor import ValueIterationExecutor
from .actions import all_actions, encode_actions
from .baseline import PPOBaseline, _as_obs, _seeded
from .encoder import EMBEDDING_DIM, HIDDEN_DIM
from .transition import ReplayBuffer, Transition, transe_loss
from .tree import ImplicitLeaves, TreeExecutor, expand_tree

TREE_CHUNK_LEAVES = 16_384  # leaves per chunk of a forward pass (measured best on 1 core, depth 3)
MAX_TREE_WIDTH = 4096
"""the most joint actions XLVIN expands at every node by default (beyond: pass a subset)"""


class XLVIN(PPOBaseline):
    """Encoder, Transition, the tree executor X and heads on [z, X] (section 3.3).

    ``executor_name`` picks the pretrained processor: "erdos-renyi-20x8" (XLVIN-R) or
    "binary-tree" (XLVIN-B); ``depth`` is the tree's depth t (= processor steps). The tree expands
    ``tree_actions`` at every node, all actions by default (width |A|). ``executor`` passes an
    executor object instead of a name (tests; the agent takes its processor over and freezes it).
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int | Sequence[int],
        executor_name: str = "erdos-renyi-20x8",
        depth: int = 1,
        *,
        embedding_dim: int = EMBEDDING_DIM,
        hidden_dim: int = HIDDEN_DIM,
        gamma: float = 0.99,
        hinge: float = 1.0,
        graphs: str = "per-action",
        encoder_shape: Sequence[int] | None = None,
        tree_actions: torch.Tensor | None = None,
        buffer_capacity: int = 50_000,
        executor: ValueIterationExecutor | None = None,
        seed: int = 0,
    ):
        super().__init__(obs_dim, n_actions, embedding_dim=embedding_dim, hidden_dim=hidden_dim, encoder_shape=encoder_shape, seed=seed, _head_dim=2 * embedding_dim)
        from ..weights import load_pretrained  # cnaplib.weights needs only cnaplib.executor

        self.depth = check_positive_int("depth", depth)
        if not hinge > 0:
            raise ValueError(f"hinge must be positive, got {hinge!r}")
        self.hinge = float(hinge)
        self.executor_name = executor_name if executor is None else None
        if tree_actions is None:
            n_joint = math.prod(self.nvec)
            if n_joint > MAX_TREE_WIDTH:
                raise ValueError(
                    f"n_actions={list(self.nvec)} has {n_joint} joint actions, more than "
                    f"MAX_TREE_WIDTH={MAX_TREE_WIDTH} to expand at every node: pass tree_actions, a subset"
                )
            actions = all_actions(self.nvec)
        else:
            actions = torch.as_tensor(tree_actions).long()
        if len(actions) == 0:
            raise ValueError("tree_actions must hold at least one action")
        self.register_buffer("tree_actions", actions, persistent=False)  # (W,) or (W, D)
        self.register_buffer("tree_action_features", encode_actions(actions, self.nvec), persistent=False)  # (W, F)
        with _seeded(seed, 1):  # (building an executor to load into draws random numbers too)
            if executor is None:
                executor = load_pretrained(executor_name)
            self.transition = Transition(embedding_dim, self.nvec, hidden_dim)
            self.executor = TreeExecutor(embedding_dim, sum(self.nvec), executor, gamma=gamma, graphs=graphs)
        self.replay = ReplayBuffer(obs_dim, buffer_capacity, seed=seed)
        self._compiled_plan = None  # see compile_planning

    @property
    def width(self) -> int:
        return len(self.tree_actions)

    def plan(self, z: torch.Tensor, actions: torch.Tensor | None = None, *, return_tree: bool = False):
        """X(z) (B, k): expand the latent tree from z (B, k) and run the executor over it.

        ``actions`` (W,) or (W, D) replaces ``tree_actions`` for this call (a sampled action set,
        say). With ``return_tree``: (X, the levels of z, the levels of executor embeddings).
        """
        features = self.tree_action_features if actions is None else encode_actions(actions, self.nvec).to(z.device)
        if return_tree:
            levels = expand_tree(z, self.transition, features, self.depth)
            out, h = self.executor(levels, features, return_nodes=True)
            return out, levels, h
        # Big trees go through in chunks of observations: the (chunk, W^t, d) intermediates then stay
        # in the CPU's cache, which makes a depth-3 tree of 10 actions 1.4-1.6x faster.
        chunk = max(1, TREE_CHUNK_LEAVES // len(features) ** self.depth)
        compiled = self._compiled_plan is not None and not torch.is_grad_enabled()
        plan = self._compiled_plan if compiled else self._plan_implicit
        return torch.cat([plan(zc, features) for zc in z.split(chunk)])

    def compile_planning(self) -> None:
        """Compile the planner (``torch.compile``) for the passes that need no gradient.

        Rollouts and evaluations then run the tree through fused kernels: on a depth-3 tree of 10
        actions the planner ran about 2x faster on this course's CPU. The PPO update keeps the
        eager path. The compiled planner computes the same function to float rounding (tested),
        and reads the parameters as they are at each call. Compiling takes up to a minute per
        batch shape, so it pays only for big trees.
        """
        self._compiled_plan = torch.compile(self._plan_implicit, dynamic=False)

    def _plan_implicit(self, z: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """X(z) with the leaves kept implicit (:class:`ImplicitLeaves`)."""
        levels = expand_tree(z, self.transition, features, self.depth - 1)
        leaves = ImplicitLeaves(levels[-1], self.transition.hidden(levels[-1][:, :, None, :], features), self.transition.out)
        return self.executor(levels, features, leaves=leaves)

    def features(self, z: torch.Tensor) -> torch.Tensor:
        """What the heads read: [z, X(z)] (B, 2k)."""
        return torch.cat([z, self.plan(z)], dim=-1)

    def auxiliary_loss(self, obs, actions, next_obs) -> torch.Tensor:
        """The TransE loss of transitions (s, a, s'), negatives drawn from the replay buffer.

        Before the buffer holds anything, the batch's own next observations, shuffled, serve.
        """
        return self._transe_and_z(obs, actions, next_obs)[0]

    def _transe_and_z(self, obs, actions, next_obs) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`auxiliary_loss` and the embeddings z of ``obs`` it computed on the way (B, k)."""
        obs, next_obs = _as_obs(obs), _as_obs(next_obs)
        if len(self.replay):
            negatives = self.replay.sample(len(obs)).to(obs.device)
        else:
            negatives = next_obs[torch.randperm(len(obs), generator=self.replay.generator).to(obs.device)]
        # One encoder pass over the three batches (flat, as the replay buffer stores observations):
        # a third of the ops of three passes.
        both = torch.cat([obs.flatten(1), next_obs.flatten(1), negatives.flatten(1)])
        z, z_next, z_negative = self.encoder(both).split(len(obs))
        z_pred_next = z + self.transition(z, encode_actions(actions, self.nvec).to(z.device))
        return transe_loss(z_pred_next, z_next, z_negative, self.hinge), z

    def on_rollout(self, obs, actions, next_obs) -> None:
        """Remember the rollout's next observations as future negatives."""
        self.replay.add(_as_obs(next_obs))
