"""The agents of section 3.3: the PPO baseline and XLVIN, which plans in a latent tree.

An observation s goes through the **Encoder** to an embedding ``z(s)`` (k = 50). XLVIN then grows
a tree in the latent space with the **Transition** model, ``z' = z + T(z, a)`` for every action
(eq. 3.3.1, 3.3.6), ``depth`` levels deep, and runs the frozen pretrained message-passing
processor of section 3.2 over it, from the leaves up to the root (appendix A.2). The root's
output ``X(s)`` and ``z(s)`` feed a linear **Policy** head (logits of a categorical distribution)
and a linear **Value** head (section 3.3.3). Encoder and Transition are also trained with the
contrastive TransE loss (eq. 3.3.3) on the agent's own transitions, negatives drawn from a replay
buffer. The PPO baseline of section 4.2 is the Encoder and the two heads, on ``z`` alone.

The tree is a stack of batched tensors, one per level, ``(B, 1, k) -> (B, W, k) -> (B, W^2, k)``:
the children of node ``i`` of a level are nodes ``i*W .. i*W + W-1`` of the next, in the order of
the expanded actions. There is no Python loop over nodes, only over the ``depth`` levels.

Both agents offer the interface ``cnaplib.ppo`` trains: ``policy_and_value``,
``auxiliary_loss`` and ``on_rollout``; :func:`make_agent` builds one by name.
"""

from __future__ import annotations

from typing import Sequence

from .actions import action_nvec, all_actions, check_nvec, encode_actions
from .baseline import PPOBaseline
from .cnap import CNAP, N_NEIGHBOURS
from .drawing import LatentTree, latent_tree
from .encoder import EMBEDDING_DIM, HIDDEN_DIM, ConvEncoder, Encoder, layer_init
from .transition import ReplayBuffer, Transition, transe_loss
from .samplers import LEARNT, SAMPLERS, NeighbourSampler, make_sampler
from .tree import GRAPHS, ImplicitLeaves, TreeExecutor, expand_sampled_tree, expand_tree, tree_message, tree_message_sent
from .xlvin import MAX_TREE_WIDTH, TREE_CHUNK_LEAVES, XLVIN
from .separate import Critic, SeparatePPO, SeparateXLVIN
from .ablations import ABLATIONS, PPOTransE, PPOWide, XLVINRandomProcessor, make_ablation

__all__ = [
    "AGENTS", "CNAP", "Critic", "SeparatePPO", "SeparateXLVIN", "ConvEncoder", "EMBEDDING_DIM", "Encoder", "GRAPHS", "HIDDEN_DIM", "ImplicitLeaves",
    "LEARNT", "LatentTree", "MAX_TREE_WIDTH", "N_NEIGHBOURS", "NeighbourSampler", "PPOBaseline", "SAMPLERS", "ReplayBuffer", "TREE_CHUNK_LEAVES",
    "Transition", "TreeExecutor", "XLVIN", "action_nvec", "all_actions", "check_nvec",
    "encode_actions", "expand_sampled_tree", "expand_tree", "latent_tree", "layer_init", "make_agent", "make_sampler", "transe_loss",
    "tree_message", "tree_message_sent",
    "ABLATIONS", "PPOTransE", "PPOWide", "XLVINRandomProcessor", "make_ablation",
]

AGENTS = {"ppo": None, "xlvin-r": "erdos-renyi-20x8", "xlvin-b": "binary-tree", "cnap-r": "erdos-renyi-mujoco"}
"""agent name -> the pretrained executor it plans with (sections 4.2 and 4.4)"""
AGENTS.update({"ppo-separate": None, "xlvin-r-separate": "erdos-renyi-20x8", "xlvin-b-separate": "binary-tree"})
# "-separate": the value from its own critic MLP on the observation, as SB3/CleanRL (agents/separate.py)
AGENTS.update(ABLATIONS)  # the executor ablation's controls (cnaplib.agents.ablations)


def make_agent(name: str, obs_dim: int, n_actions: int | Sequence[int], *, depth: int = 1, seed: int = 0,
               device: str | None = None, **kwargs) -> PPOBaseline:
    """Build an agent by name: "ppo" (baseline), "xlvin-r" or "xlvin-b" (section 4.2), or "cnap-r",
    CNAP with neighbour sampling (section 4.4: pass ``sampler``, ``n_neighbours``, ...).

    ``n_actions``: an int (Discrete), or the nvec of a MultiDiscrete space (CNAP, section 3.4).
    ``device``: where it lives, "cpu" or "cuda" (default :func:`cnaplib.devices.current_device`,
    the command line's ``--device``). Its weights are drawn on the CPU first, so one seed gives the
    same initial weights on either.

    Keyword arguments beyond ``depth``, ``seed`` and ``device`` go to :class:`XLVIN` (and the
    shared sizes to both). One seed gives the same initial weights and the same negative samples.
    """
    from ..devices import current_device, resolve_device

    if name not in AGENTS:
        raise ValueError(f"name must be one of {list(AGENTS)}, got {name!r}")
    device = current_device() if device is None else resolve_device(device, "device")
    if name == "ppo":
        agent = PPOBaseline(obs_dim, n_actions, seed=seed, **kwargs)
    elif name in ABLATIONS:
        agent = make_ablation(name, obs_dim, n_actions, depth=depth, seed=seed, **kwargs)
    elif name == "ppo-separate":
        agent = SeparatePPO(obs_dim, n_actions, seed=seed, **kwargs)
    elif name.endswith("-separate"):
        agent = SeparateXLVIN(obs_dim, n_actions, AGENTS[name], depth, seed=seed, **kwargs)
    elif name == "cnap-r":
        agent = CNAP(obs_dim, n_actions, AGENTS[name], depth, seed=seed, **kwargs)
    else:
        agent = XLVIN(obs_dim, n_actions, AGENTS[name], depth, seed=seed, **kwargs)
    return agent.to(device)
