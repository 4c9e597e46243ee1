"""Helpers shared by the tests of ``cnaplib.agents`` (tests/test_agents_*.py).

A plain module imported by name (like fixtures_table_4_1): small random trees and executors, and
a reference tree executor written with ``MessagePassing.forward`` on the dense tree graph.
"""

import hashlib

import numpy as np
import torch

from cnaplib.agents import Transition, TreeExecutor, all_actions, encode_actions, expand_tree
from cnaplib.executor import ExecutorConfig, ValueIterationExecutor

K = 6  # a small embedding for the structural tests


def random_executor(layernorm=False, aggregation="sum", hidden_dim=5, seed=0):
    torch.manual_seed(seed)
    return ValueIterationExecutor(ExecutorConfig(hidden_dim=hidden_dim, layernorm=layernorm, aggregation=aggregation))


def small_tree(width, depth, *, layernorm=False, aggregation="sum", graphs="per-action", batch=3, seed=0):
    """A Transition, a TreeExecutor on a random processor, and the levels grown from random z."""
    torch.manual_seed(seed)
    transition = Transition(K, [width])
    tree = TreeExecutor(K, width, random_executor(layernorm, aggregation, seed=seed), gamma=0.9, graphs=graphs)
    actions = encode_actions(all_actions([width]), [width])  # (W, W)
    levels = expand_tree(torch.randn(batch, K), transition, actions, depth)
    return transition, tree, actions, levels


def dense_tree_adjacency(width, depth):
    """(W, N, N) adjacency per action: [a, parent, child] = 1, nodes numbered level by level."""
    sizes = [width**level for level in range(depth + 1)]
    starts = np.cumsum([0] + sizes)
    n = starts[-1]
    adjacency = torch.zeros(width, n, n)
    for level in range(depth):  # a loop is fine in a reference
        for i in range(sizes[level]):
            for a in range(width):
                adjacency[a, starts[level] + i, starts[level + 1] + i * width + a] = 1
    return adjacency, starts


def dense_tree_executor(tree, levels, actions, width, depth):
    """The tree executor written with MessagePassing.forward on the dense tree graph(s).

    One processor step per level from the leaves up: each step runs on the whole graph and keeps
    the new embeddings of that level's nodes only.
    """
    adjacency, starts = dense_tree_adjacency(width, depth)  # (W, N, N)
    edges = tree.edge_embeddings(actions)  # (W, H)
    edge_h = adjacency[..., None] * edges[:, None, None, :]  # (W, N, N, H): edge child -> parent
    h = tree.input_layer(torch.cat(levels, dim=1))  # (B, N, H)
    for level in reversed(range(depth)):
        if tree.graphs == "per-action":
            out = tree.processor(h[:, None], adjacency[None], edge_h=edge_h[None]).amax(dim=1)  # max over action graphs
        else:
            out = tree.processor(h, adjacency.sum(0), edge_h=edge_h.sum(0))
        h = h.clone()
        h[:, starts[level] : starts[level + 1]] = out[:, starts[level] : starts[level + 1]]
    return tree.output_layer(h[:, 0])


def weights_sha(agent) -> str:
    """A hash of a state dict's bytes: equal within one machine, which is all determinism promises."""
    h = hashlib.sha256()
    for k, v in sorted(agent.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


SIGNATURE_TOLERANCE = 1e-3
"""How far two :func:`weights_signature` may differ and still be the same initial weights. The
same seed gives weights that differ in the last bits between CPU instruction sets (orthogonal
initialisation goes through MKL's QR): on this project's machines up to 5e-6 a weight and 5e-5 in
a signature. Another seed or another order of draws moves the projection by about the weights'
norm (1 to 100)."""


def weights_signature(agent) -> tuple[float, float]:
    """(sum of |w|, projection on a fixed random +-1 vector) of an agent's whole state dict, in float64.

    A comparison that survives last-bit differences between machines, where a hash of the bytes
    would not, and still tells one seed's initial weights from another's."""
    flat = np.concatenate([v.detach().cpu().double().flatten().numpy() for _, v in sorted(agent.state_dict().items())])
    signs = np.random.default_rng(0).choice([-1.0, 1.0], size=flat.size)
    return float(np.abs(flat).sum()), float(flat @ signs)


def assert_signature(agent, expected: tuple[float, float]) -> None:
    got = weights_signature(agent)
    assert np.allclose(got, expected, rtol=0, atol=SIGNATURE_TOLERANCE), f"initial weights changed: signature {got}, expected {expected}"
