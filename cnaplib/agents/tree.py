"""The latent tree and the executor over it (section 3.3.2, appendix A.2).

The tree is a stack of batched tensors, one per level, ``(B, 1, k) -> (B, W, k) -> (B, W^2, k)``:
the children of node ``i`` of a level are nodes ``i*W .. i*W + W-1`` of the next, in the order of
the expanded actions. There is no Python loop over nodes, only over the ``depth`` levels.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..executor import MessagePassing, ValueIterationExecutor
from .transition import Transition

GRAPHS = ("per-action", "joint")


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
    w_recv, _, w_edge = processor.message.weight.split(processor.hidden_dim, dim=1)  # each (H, H)
    return _level_update(processor, h_parent, sent, e_children @ w_edge.T, w_recv, graphs)


def _level_update(processor: MessagePassing, h_parent, sent, edge_part, w_recv, graphs: str):
    """:func:`tree_message_sent` given the edges' part of the messages, ``edge_part = e @ W_edge.T``:
    the same for every level of a tree, so :class:`TreeExecutor` computes it once per pass."""
    from_parent = h_parent @ w_recv.T + processor.message.bias  # (..., P, H)
    if graphs == "per-action":
        if isinstance(processor.norm, nn.Identity):  # max_a (c + m_a) = c + max_a m_a: no (P, W, H) sum
            return h_parent + from_parent + (sent + edge_part).amax(dim=-2)
        messages = from_parent[..., None, :] + sent + edge_part  # (..., P, W, H)
        return processor.norm(h_parent[..., None, :] + messages).amax(dim=-2)
    if graphs == "joint":
        messages = from_parent[..., None, :] + sent + edge_part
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
        # The processor's weights split once per pass, and the edges' part of every message, the
        # same at every level (a pass of a depth-2 tree then costs 30% fewer ops).
        w_recv, w_send, w_edge = self.processor.message.weight.split(self.processor.hidden_dim, dim=1)
        edge_part = self.edge_embeddings(action_features) @ w_edge.T  # (W, H)
        h = [self.input_layer(z) for z in levels]  # (B, W^l, H) per level
        if leaves is not None:
            if return_nodes:
                raise ValueError("return_nodes needs the materialised tree: pass no leaves")
            sent = leaves.affine(w_send @ self.input_layer.weight, w_send @ self.input_layer.bias)  # (B, P, W, H)
            h[-1] = _level_update(self.processor, h[-1], sent, edge_part, w_recv, self.graphs)
        for level in reversed(range(len(levels) - 1)):
            parents = h[level]  # (B, P, H)
            children = h[level + 1].unflatten(1, (parents.shape[1], w))  # (B, P, W, H)
            h[level] = _level_update(self.processor, parents, children @ w_send.T, edge_part, w_recv, self.graphs)
        root = self.output_layer(h[0][:, 0])  # (B, k)
        return (root, h) if return_nodes else root

    def forward_sampled(self, levels: list[torch.Tensor], level_features: list[torch.Tensor], *,
                        return_nodes: bool = False, leaves: ImplicitLeaves | None = None):
        """:meth:`forward` on a tree whose nodes have children of their own (CNAP's sampled trees).

        ``level_features[l]`` (B, P_l, K, F): the one-hot actions of the K children of each of the
        P_l nodes of level l; the levels are ``[(B, 1, k), (B, K, k), ..., (B, K^t, k)]`` as
        :func:`expand_sampled_tree` grows them. The edges' part of the messages now differs per
        node, so it is computed per level, in one matmul on the one-hot codes (:meth:`_edge_part`).
        With ``leaves``, ``levels`` stop at the leaves' parents, as in :meth:`forward`. Where every
        node has the same children this equals :meth:`forward` (tests check it).
        """
        w_recv, w_send, w_edge = self.processor.message.weight.split(self.processor.hidden_dim, dim=1)
        edge_map = self._edge_map(w_edge)
        h = [self.input_layer(z) for z in levels]
        if leaves is not None:
            if return_nodes:
                raise ValueError("return_nodes needs the materialised tree: pass no leaves")
            sent = leaves.affine(w_send @ self.input_layer.weight, w_send @ self.input_layer.bias)  # (B, P, K, H)
            edge_part = self._edge_part(level_features[-1], edge_map)
            h[-1] = _level_update(self.processor, h[-1], sent, edge_part, w_recv, self.graphs)
        for level in reversed(range(len(levels) - 1)):
            parents, features = h[level], level_features[level]  # (B, P, H), (B, P, K, F)
            children = h[level + 1].unflatten(1, features.shape[1:3])  # (B, P, K, H)
            edge_part = self._edge_part(features, edge_map)  # (B, P, K, H)
            h[level] = _level_update(self.processor, parents, children @ w_send.T, edge_part, w_recv, self.graphs)
        root = self.output_layer(h[0][:, 0])
        return (root, h) if return_nodes else root

    def _edge_map(self, w_edge: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The edge layer and the processor's edge weights as one affine map of the one-hot action:
        ``edge_layer([a, gamma]) @ w_edge.T = a @ A + c`` with ``A`` (F, H) and ``c`` (H,)."""
        weight, bias = self.edge_layer.weight, self.edge_layer.bias  # (H_e, F + 1), (H_e,)
        return (w_edge @ weight[:, :-1]).T, w_edge @ (weight[:, -1] * self.gamma + bias)

    @staticmethod
    def _edge_part(features: torch.Tensor, edge_map: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        matrix, offset = edge_map
        return features @ matrix + offset


def expand_sampled_tree(z: torch.Tensor, transition: Transition, sample, encode, depth: int):
    """Grow a tree whose every node draws its own children: (levels, per-level one-hot features, actions).

    ``sample(parents (B, P, k)) -> actions (B, P, K, D)``; ``encode(actions) -> (B, P, K, F)``.
    The children of node i of a level are nodes ``i*K .. i*K + K-1`` of the next, as in
    :func:`expand_tree`; levels ``[(B, 1, k), (B, K, k), ..., (B, K^depth, k)]``.
    """
    levels, features, actions = [z[:, None, :]], [], []
    for _ in range(depth):
        parents = levels[-1]  # (B, P, k)
        with torch.no_grad():  # a draw has no gradient; the learnt samplers learn from their own loss
            drawn = sample(parents)
        f = encode(drawn)  # (B, P, K, F)
        children = parents[:, :, None, :] + transition(parents[:, :, None, :], f)  # (B, P, K, k)
        levels.append(children.flatten(1, 2))
        features.append(f)
        actions.append(drawn)
    return levels, features, actions
