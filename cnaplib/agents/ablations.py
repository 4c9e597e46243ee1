"""Controls that isolate XLVIN's executor (issue 13, section 3: "does the executor help?").

XLVIN-R differs from the PPO baseline in three ways besides planning with a pretrained processor:
its Encoder is also trained with the TransE loss, its heads read an input twice as wide
([z, X], 2k), and it has more trainable parameters. Each control keeps all but one of these:

* ``xlvin-r-random`` (:class:`XLVINRandomProcessor`): XLVIN-R whose frozen processor (and the
  edge encoder its edge layer starts from) is randomly initialised instead of pretrained: the
  same tree, shapes, TransE loss and trainable parameters; only what the processor computes
  differs. For one seed every trainable weight starts as XLVIN-R's does, except the edge layer,
  which is read from the random executor's edge encoder.
* ``ppo-transe`` (:class:`PPOTransE`): the baseline plus a Transition model trained with the
  TransE loss (same replay buffer, same ``aux_coef``), no tree: heads on z. For one seed its
  Encoder and heads start as the baseline's.
* ``ppo-wide`` (:class:`PPOWide`): the baseline whose heads read ``[z, W(z)]`` (2k wide, as
  XLVIN's ``[z, X]``), ``W`` a trainable MLP ``k -> h -> k`` whose hidden width ``h`` is chosen so
  that the trainable parameter count is as close to XLVIN-R's as whole units allow
  (:func:`wide_hidden_dim`); no TransE loss. For one seed its Encoder and heads start as XLVIN-R's.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from ..checks import check_positive_int
from ..executor import ValueIterationExecutor
from .baseline import PPOBaseline, _seeded
from .encoder import EMBEDDING_DIM, HIDDEN_DIM, layer_init
from .transition import ReplayBuffer, Transition
from .xlvin import XLVIN

RANDOM_PROCESSOR_STREAM = 2
"""seed stream of the random executor (streams 0 and 1 draw the agent's own layers)"""
WIDE_TRUNK_STREAM = 3
"""seed stream of ppo-wide's extra MLP"""


class XLVINRandomProcessor(XLVIN):
    """XLVIN whose frozen processor is randomly initialised, of the pretrained one's shape.

    The executor named ``executor_name`` is loaded as XLVIN loads it (so every other layer is drawn
    exactly as XLVIN's for this seed), then a fresh :class:`ValueIterationExecutor` of the same
    configuration, seeded from ``(seed, RANDOM_PROCESSOR_STREAM)``, replaces its processor's
    weights, and the edge layer is re-derived from the fresh edge encoder. The processor stays
    frozen.
    """

    def __init__(self, obs_dim: int, n_actions: int | Sequence[int], executor_name: str = "erdos-renyi-20x8",
                 depth: int = 1, *, seed: int = 0, **kwargs):
        super().__init__(obs_dim, n_actions, executor_name, depth, seed=seed, **kwargs)
        from ..weights import PRETRAINED

        if executor_name not in PRETRAINED:
            raise ValueError(f"executor_name must be one of {list(PRETRAINED)}, got {executor_name!r}")
        with _seeded(seed, RANDOM_PROCESSOR_STREAM):
            random_executor = ValueIterationExecutor(PRETRAINED[executor_name].config)
        tree = self.executor
        with torch.no_grad():
            tree.processor.load_state_dict(random_executor.processor.state_dict())
            w = random_executor.edge_encoder.weight  # (H, 2): (gamma, p), as TreeExecutor reads it
            tree.edge_layer.weight.zero_()
            tree.edge_layer.weight[:, -1] = w[:, 0]
            tree.edge_layer.bias.copy_(w[:, 1] + random_executor.edge_encoder.bias)
        tree.processor.requires_grad_(False)
        self.random_processor = True


class PPOTransE(PPOBaseline):
    """The PPO baseline plus a Transition model and its TransE loss; the heads read z alone."""

    def __init__(self, obs_dim: int, n_actions: int | Sequence[int], *, embedding_dim: int = EMBEDDING_DIM,
                 hidden_dim: int = HIDDEN_DIM, hinge: float = 1.0, encoder_shape: Sequence[int] | None = None,
                 buffer_capacity: int = 50_000, seed: int = 0):
        super().__init__(obs_dim, n_actions, embedding_dim=embedding_dim, hidden_dim=hidden_dim,
                         encoder_shape=encoder_shape, seed=seed)
        if not hinge > 0:
            raise ValueError(f"hinge must be positive, got {hinge!r}")
        self.hinge = float(hinge)
        with _seeded(seed, 1):
            self.transition = Transition(embedding_dim, self.nvec, hidden_dim)
        self.replay = ReplayBuffer(obs_dim, buffer_capacity, seed=seed)

    # XLVIN's TransE loss, read from the same attributes (encoder, transition, replay, nvec, hinge).
    _transe_and_z = XLVIN._transe_and_z
    auxiliary_loss = XLVIN.auxiliary_loss
    on_rollout = XLVIN.on_rollout


def _linear_count(n_in: int, n_out: int, bias: bool = True) -> int:
    return n_in * n_out + (n_out if bias else 0)


def xlvin_extra_parameters(nvec: Sequence[int], *, embedding_dim: int = EMBEDDING_DIM, hidden_dim: int = HIDDEN_DIM,
                           executor_hidden_dim: int = 50) -> int:
    """Trainable parameters XLVIN has beyond the Encoder and 2k-wide heads: Transition + the tree's layers."""
    k, d, f, h = embedding_dim, hidden_dim, sum(nvec), executor_hidden_dim
    transition = _linear_count(k, d) + _linear_count(f, d, bias=False) + _linear_count(d, d) + 2 * d + _linear_count(d, k)
    tree = _linear_count(k, h) + _linear_count(f + 1, h) + _linear_count(h, k)
    return transition + tree


def wide_hidden_dim(nvec: Sequence[int], *, embedding_dim: int = EMBEDDING_DIM, hidden_dim: int = HIDDEN_DIM,
                    executor_hidden_dim: int = 50) -> int:
    """Hidden width h of ppo-wide's MLP ``k -> h -> k`` (``h (2k + 1) + k`` parameters) closest to
    XLVIN's extra parameters (:func:`xlvin_extra_parameters`)."""
    k = embedding_dim
    extra = xlvin_extra_parameters(nvec, embedding_dim=k, hidden_dim=hidden_dim, executor_hidden_dim=executor_hidden_dim)
    return max(1, round((extra - k) / (2 * k + 1)))


class PPOWide(PPOBaseline):
    """The PPO baseline with heads on ``[z, W(z)]`` (2k wide), ``W`` a trainable MLP ``k -> h -> k``.

    ``wide_hidden``: h; by default :func:`wide_hidden_dim`, which matches XLVIN-R's trainable
    parameter count (of the executor ``executor_hidden_dim`` wide) as closely as a whole h can.
    """

    def __init__(self, obs_dim: int, n_actions: int | Sequence[int], *, embedding_dim: int = EMBEDDING_DIM,
                 hidden_dim: int = HIDDEN_DIM, encoder_shape: Sequence[int] | None = None,
                 wide_hidden: int | None = None, executor_hidden_dim: int = 50, seed: int = 0):
        super().__init__(obs_dim, n_actions, embedding_dim=embedding_dim, hidden_dim=hidden_dim,
                         encoder_shape=encoder_shape, seed=seed, _head_dim=2 * embedding_dim)
        if wide_hidden is None:
            wide_hidden = wide_hidden_dim(self.nvec, embedding_dim=embedding_dim, hidden_dim=hidden_dim,
                                          executor_hidden_dim=executor_hidden_dim)
        self.wide_hidden = check_positive_int("wide_hidden", wide_hidden)
        with _seeded(seed, WIDE_TRUNK_STREAM):
            self.wide = nn.Sequential(
                layer_init(nn.Linear(embedding_dim, self.wide_hidden)),
                nn.ReLU(),
                layer_init(nn.Linear(self.wide_hidden, embedding_dim)),
            )

    def features(self, z: torch.Tensor) -> torch.Tensor:
        """What the heads read: [z, W(z)] (B, 2k)."""
        return torch.cat([z, self.wide(z)], dim=-1)


ABLATIONS = {"xlvin-r-random": "erdos-renyi-20x8", "ppo-transe": None, "ppo-wide": None}
"""control agent name -> the executor whose shape it takes (None: no tree)"""


def make_ablation(name: str, obs_dim: int, n_actions: int | Sequence[int], *, depth: int = 1, seed: int = 0, **kwargs):
    """Build one of :data:`ABLATIONS` (``depth`` applies to xlvin-r-random only)."""
    if name not in ABLATIONS:
        raise ValueError(f"name must be one of {list(ABLATIONS)}, got {name!r}")
    if name == "xlvin-r-random":
        return XLVINRandomProcessor(obs_dim, n_actions, ABLATIONS[name], depth, seed=seed, **kwargs)
    if name == "ppo-transe":
        return PPOTransE(obs_dim, n_actions, seed=seed, **kwargs)
    from ..weights import PRETRAINED

    hd = PRETRAINED[ABLATIONS["xlvin-r-random"]].config.hidden_dim  # match XLVIN-R's executor
    return PPOWide(obs_dim, n_actions, seed=seed, executor_hidden_dim=hd, **kwargs)
