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

import math
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.distributions import Distribution

from .checks import check_positive_int
from .distributions import factorised_categorical
from .executor import MessagePassing, ValueIterationExecutor
from .threads import torch_threads

EMBEDDING_DIM = 50
"""k, the size of a state embedding (appendix A.5.2)"""
HIDDEN_DIM = 64
"""hidden width of the Encoder and Transition MLPs (appendix A.5.2)"""
GRAPHS = ("per-action", "joint")
TREE_CHUNK_LEAVES = 16_384  # leaves per chunk of a forward pass (measured best on 1 core, depth 3)
MAX_TREE_WIDTH = 4096
"""the most joint actions XLVIN expands at every node by default (beyond: pass a subset)"""
AGENTS = {"ppo": None, "xlvin-r": "erdos-renyi-20x8", "xlvin-b": "binary-tree"}
"""agent name -> the pretrained executor it plans with (section 4.2)"""


# --------------------------------------------------------------------------------------------
# Actions: one-hot per dimension (Discrete: nvec = [n]; MultiDiscrete: nvec = [n_0, n_1, ...])
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Encoder, Transition and the TransE loss (section 3.3.1)
# --------------------------------------------------------------------------------------------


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
        return self.net[:-1](self.state_in(z) + self.action_in(action_features))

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


# --------------------------------------------------------------------------------------------
# The latent tree and the executor over it (section 3.3.2, appendix A.2)
# --------------------------------------------------------------------------------------------


def expand_tree(z: torch.Tensor, transition: Transition, action_features: torch.Tensor, depth: int) -> list[torch.Tensor]:
    """Grow the latent tree: levels ``[(B, 1, k), (B, W, k), ..., (B, W^depth, k)]``.

    Every node of a level is expanded by every one of the W actions (one-hot ``(W, F)``): the
    child of node i under action j is node ``i*W + j`` of the next level, ``z + T(z, a_j)``.
    """
    levels = [z[:, None, :]]  # (B, 1, k)
    for _ in range(depth):
        parents = levels[-1]  # (B, P, k)
        children = parents[:, :, None, :] + transition(parents[:, :, None, :], action_features)  # (B, P, W, k)
        levels.append(children.flatten(1, 2))  # (B, P*W, k)
    return levels


@dataclass
class ImplicitLeaves:
    """The deepest level of a tree, never materialised: leaf j of parent i is ``z_i + out(u_ij)``.

    ``parents`` (B, P, k) are the leaves' parents, ``hidden`` (B, P, W, d) the Transition's hidden
    layer for every (parent, action), ``out`` its linear output layer. The executor reads a leaf
    only through an affine map ``A z + b`` (its input layer, then the processor's sender weights),
    and an affine map of ``z + out(u)`` is ``A z + (A W_out) u + (A b_out + b)``: the product
    ``A W_out`` is a small (H, d) matrix, so the W^t leaves cost one matmul, not three, and no
    (B, W^t, k) tensor of leaf embeddings is ever built. On a depth-3 tree of 10 actions the
    leaves are 90% of the nodes, and a forward pass is about 1.5x faster (tests check it equals the
    materialised tree).
    """

    parents: torch.Tensor
    hidden: torch.Tensor
    out: nn.Linear

    def affine(self, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """``weight @ leaf + bias`` for every leaf: (B, P, W, weight.shape[0])."""
        per_parent = self.parents @ weight.T + (weight @ self.out.bias + bias)  # (B, P, H)
        return per_parent[..., None, :] + self.hidden @ (weight @ self.out.weight).T


def tree_message(processor: MessagePassing, h_parent, h_children, e_children, graphs: str = "per-action"):
    """One processor step at the parents of a tree level: (..., P, H).

    h_parent (..., P, H); h_children (..., P, W, H), the W children of each parent; e_children,
    the embeddings of the edges child -> parent, broadcastable to (..., P, W, H). The message of a
    child is ``processor.message([h_parent, h_child, e])``, computed from its split weights.

    ``graphs="per-action"``: every action is its own graph, as in ``ValueIterationExecutor``; in
    the graph of action a a parent's only neighbour is its child under a, so the processor gives
    ``norm(h + M(h, h_child_a, e_a))`` per action, and the max over actions is taken after it.
    ``graphs="joint"``: one graph holding all the children (the original XLVIN code), aggregated
    with the processor's own aggregation (sum or max), ``norm(h + agg_a M(h, h_child_a, e_a))``.
    Either equals ``MessagePassing.forward`` on the dense tree adjacency (tests check this).
    """
    _, w_send, _ = processor.message.weight.split(processor.hidden_dim, dim=1)
    return tree_message_sent(processor, h_parent, h_children @ w_send.T, e_children, graphs)


def tree_message_sent(processor: MessagePassing, h_parent, sent, e_children, graphs: str = "per-action"):
    """:func:`tree_message` given ``sent = h_children @ W_send.T`` (..., P, W, H), the children's part."""
    hd = processor.hidden_dim
    w_recv, _, w_edge = processor.message.weight.split(hd, dim=1)  # each (H, H)
    from_parent = h_parent @ w_recv.T + processor.message.bias  # (..., P, H)
    if graphs == "per-action":
        if isinstance(processor.norm, nn.Identity):  # max_a (c + m_a) = c + max_a m_a: no (P, W, H) sum
            return h_parent + from_parent + (sent + e_children @ w_edge.T).amax(dim=-2)
        messages = from_parent[..., None, :] + sent + e_children @ w_edge.T  # (..., P, W, H)
        return processor.norm(h_parent[..., None, :] + messages).amax(dim=-2)
    if graphs == "joint":
        messages = from_parent[..., None, :] + sent + e_children @ w_edge.T
        agg = messages.sum(-2) if processor.aggregation == "sum" else messages.amax(-2)
        return processor.norm(h_parent + agg)
    raise ValueError(f"graphs must be one of {GRAPHS}, got {graphs!r}")


class TreeExecutor(nn.Module):
    """X: the frozen pretrained processor run over a latent tree, with trainable layers around it.

    * input layer: Linear(k -> H) on each node's z (node features, eq. 3.3.4);
    * edge layer: Linear(F + 1 -> H) on ``(one-hot a, gamma)`` (edge features, eq. 3.3.5). The
      pretrained edge encoder reads ``(gamma, p)`` and cannot see an action, so this layer is new.
      It starts as the pretrained encoder of a deterministic edge, ``edge_encoder(gamma, p=1)``,
      for every action (zero weights on the one-hot), and learns how actions differ;
    * the processor: ``depth`` steps from the leaves up, one per level, each parent hearing from
      its W children (as the Bellman update reads successors); its weights are frozen
      (``requires_grad=False``) yet pass gradients on to the layers before it;
    * output layer: Linear(H -> k) on the root.

    On a tree, value iteration from the leaves converges in one backup per level, so each
    non-leaf node is updated exactly once, from its children's updated embeddings.
    """

    def __init__(self, embedding_dim: int, action_dim: int, executor: ValueIterationExecutor, *, gamma: float = 0.99, graphs: str = "per-action"):
        super().__init__()
        if graphs not in GRAPHS:
            raise ValueError(f"graphs must be one of {GRAPHS}, got {graphs!r}")
        if not 0 <= gamma <= 1:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
        hd = executor.config.hidden_dim
        self.gamma = float(gamma)
        self.graphs = graphs
        self.input_layer = nn.Linear(embedding_dim, hd)
        self.edge_layer = nn.Linear(action_dim + 1, hd)
        with torch.no_grad():
            w = executor.edge_encoder.weight  # (H, 2): (gamma, p)
            self.edge_layer.weight.zero_()
            self.edge_layer.weight[:, -1] = w[:, 0]
            self.edge_layer.bias.copy_(w[:, 1] + executor.edge_encoder.bias)
        self.processor = executor.processor
        self.processor.requires_grad_(False)
        self.output_layer = nn.Linear(hd, embedding_dim)

    def edge_embeddings(self, action_features: torch.Tensor) -> torch.Tensor:
        """(W, F) one-hot actions -> (W, H) embeddings of the edges ``(a, gamma)``."""
        gamma = torch.full_like(action_features[..., :1], self.gamma)
        return self.edge_layer(torch.cat([action_features, gamma], dim=-1))

    def forward(self, levels: list[torch.Tensor], action_features: torch.Tensor, *, return_nodes: bool = False,
                leaves: ImplicitLeaves | None = None):
        """Levels ``[(B, 1, k), ..., (B, W^t, k)]`` -> the root output X (B, k).

        With ``return_nodes``, also each level's processed embeddings ``[(B, W^l, H)]`` (the leaves
        keep their input-layer embedding). With ``leaves``, ``levels`` stop at the leaves' parents
        and the leaves are read from the :class:`ImplicitLeaves` (the same X, faster).
        """
        w = action_features.shape[0]
        edges = self.edge_embeddings(action_features)  # (W, H)
        h = [self.input_layer(z) for z in levels]  # (B, W^l, H) per level
        if leaves is not None:
            if return_nodes:
                raise ValueError("return_nodes needs the materialised tree: pass no leaves")
            w_send = self.processor.message.weight.split(self.processor.hidden_dim, dim=1)[1]
            sent = leaves.affine(w_send @ self.input_layer.weight, w_send @ self.input_layer.bias)  # (B, P, W, H)
            h[-1] = tree_message_sent(self.processor, h[-1], sent, edges, self.graphs)
        for level in reversed(range(len(levels) - 1)):
            parents = h[level]  # (B, P, H)
            children = h[level + 1].unflatten(1, (parents.shape[1], w))  # (B, P, W, H)
            h[level] = tree_message(self.processor, parents, children, edges, self.graphs)
        root = self.output_layer(h[0][:, 0])  # (B, k)
        return (root, h) if return_nodes else root


# --------------------------------------------------------------------------------------------
# Agents: heads on z (PPO baseline) or on [z, X] (XLVIN), section 3.3.3
# --------------------------------------------------------------------------------------------


def _as_obs(obs) -> torch.Tensor:
    return torch.as_tensor(obs, dtype=torch.float32)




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
        from .weights import load_pretrained  # cnaplib.weights needs only cnaplib.executor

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
        obs, next_obs = _as_obs(obs), _as_obs(next_obs)
        z = self.encoder(obs)  # (B, k)
        z_next = self.encoder(next_obs)
        z_pred_next = z + self.transition(z, encode_actions(actions, self.nvec).to(z.device))
        if len(self.replay):
            negatives = self.replay.sample(len(obs)).to(obs.device)
        else:
            negatives = next_obs[torch.randperm(len(obs), generator=self.replay.generator).to(obs.device)]
        return transe_loss(z_pred_next, z_next, self.encoder(negatives), self.hinge)

    def on_rollout(self, obs, actions, next_obs) -> None:
        """Remember the rollout's next observations as future negatives."""
        self.replay.add(_as_obs(next_obs))


def make_agent(name: str, obs_dim: int, n_actions: int | Sequence[int], *, depth: int = 1, seed: int = 0, **kwargs) -> PPOBaseline:
    """Build an agent by name: "ppo" (baseline), "xlvin-r" or "xlvin-b" (section 4.2).

    ``n_actions``: an int (Discrete), or the nvec of a MultiDiscrete space (CNAP, section 3.4).

    Keyword arguments beyond ``depth`` and ``seed`` go to :class:`XLVIN` (and the shared sizes to
    both). One seed gives the same initial weights and the same negative samples.
    """
    if name not in AGENTS:
        raise ValueError(f"name must be one of {list(AGENTS)}, got {name!r}")
    if name == "ppo":
        return PPOBaseline(obs_dim, n_actions, seed=seed, **kwargs)
    return XLVIN(obs_dim, n_actions, AGENTS[name], depth, seed=seed, **kwargs)


# --------------------------------------------------------------------------------------------
# One observation's tree, flattened for drawing
# --------------------------------------------------------------------------------------------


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
