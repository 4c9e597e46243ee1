"""The latent tree and its executor (cnaplib.agents.tree): shapes, what reaches the root, the
reference on the dense tree graph, the edge layer's start."""

import numpy as np
import pytest
import torch

from agents_helpers import K, dense_tree_adjacency, dense_tree_executor, random_executor, small_tree
from cnaplib.agents import (
    Transition,
    TreeExecutor,
    encode_actions,
    expand_tree,
    latent_tree,
    make_agent,
    tree_message,
)
from cnaplib.weights import load_pretrained


@pytest.mark.parametrize("depth", [1, 2, 3])
@pytest.mark.parametrize("width", [2, 3])
def test_tree_shapes_and_node_count(depth, width):
    transition, tree, actions, levels = small_tree(width, depth)
    assert [tuple(z.shape) for z in levels] == [(3, width**level, K) for level in range(depth + 1)]
    x, h = tree(levels, actions, return_nodes=True)
    assert x.shape == (3, K)
    assert [tuple(e.shape) for e in h] == [(3, width**level, 5) for level in range(depth + 1)]
    # child j of node i sits at i*W + j of the next level and is z_i + T(z_i, a_j)
    parent, child = levels[depth - 1][:, -1], levels[depth][:, -1]
    torch.testing.assert_close(child, parent + transition(parent, actions[-1]))

    agent = make_agent("xlvin-r", 4, width, depth=depth, seed=0)
    t = latent_tree(agent, np.zeros(4))
    n = sum(width**level for level in range(depth + 1))
    assert t.n_nodes == n and t.z.shape == (n, 50) and t.h.shape == (n, 50) and t.output.shape == (50,)
    assert t.parent[0] == -1 and t.action[0] == -1 and t.depth[0] == 0
    assert np.all(t.depth[1:] == t.depth[t.parent[1:]] + 1)
    assert np.bincount(t.parent[1:]).tolist() == [width] * (n - width**depth)  # every inner node has W children
    with torch.no_grad():  # an edge's label is the action that makes the child from its parent
        a = agent.tree_action_features[t.action[1:]]
        expected = torch.as_tensor(t.z[t.parent[1:]]) + agent.transition(torch.as_tensor(t.z[t.parent[1:]]), a)
    np.testing.assert_allclose(t.z[1:], expected.numpy(), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("depth", [1, 2])
def test_root_changes_when_any_leaf_changes(depth):
    _, tree, actions, levels = small_tree(2, depth)
    with torch.no_grad():
        x = tree(levels, actions)
        for leaf in range(levels[-1].shape[1]):
            perturbed = [z.clone() for z in levels]
            perturbed[-1][:, leaf] += 3.0 * torch.randn(K)
            changed = (tree(perturbed, actions) - x).abs().amax(-1)  # (B,)
            assert torch.all(changed > 1e-4), f"leaf {leaf} does not reach the root"


@pytest.mark.parametrize("depth", [1, 2])
def test_root_unchanged_when_the_tree_is_expanded_identically(depth):
    """Expanding an action twice adds identical subtrees: the max over actions does not see them."""
    torch.manual_seed(0)
    transition = Transition(K, [2])
    tree = TreeExecutor(K, 2, random_executor(layernorm=True), gamma=0.9)
    z = torch.randn(4, K)
    with torch.no_grad():
        roots = []
        for acts in ([0, 1], [0, 1, 1, 0], [1, 0, 0]):
            a = encode_actions(torch.tensor(acts), [2])
            roots.append(tree(expand_tree(z, transition, a, depth), a))
            roots.append(tree(expand_tree(z, transition, a, depth), a))  # and twice the same call
    for other in roots[1:]:
        torch.testing.assert_close(other, roots[0])


@pytest.mark.parametrize("graphs", ["per-action", "joint"])
@pytest.mark.parametrize("aggregation", ["sum", "max"])
@pytest.mark.parametrize("layernorm", [False, True])
def test_tree_executor_equals_message_passing_on_the_dense_tree(graphs, aggregation, layernorm):
    width, depth = 3, 2
    _, tree, actions, levels = small_tree(width, depth, layernorm=layernorm, aggregation=aggregation, graphs=graphs)
    with torch.no_grad():
        torch.testing.assert_close(tree(levels, actions), dense_tree_executor(tree, levels, actions, width, depth), rtol=1e-5, atol=1e-5)


def test_tree_message_sum_equals_message_passing_with_edge_sums():
    """The joint sum step is MessagePassing's sum identity deg*(W_r h + b) + W_s sum h + W_e sum e."""
    width = 3
    processor = random_executor(hidden_dim=4).processor
    adjacency, _ = dense_tree_adjacency(width, 1)  # root 0 with children 1..3
    torch.manual_seed(1)
    h = torch.randn(2, 1 + width, 4)  # (B, N, H)
    edges = torch.randn(width, 4)  # (W, H)
    edge_h_sum = torch.zeros(1 + width, 4)
    edge_h_sum[0] = edges.sum(0)
    expected = processor(h, adjacency.sum(0), edge_h_sum=edge_h_sum)[:, :1]
    got = tree_message(processor, h[:, :1], h[:, None, 1:], edges, graphs="joint")
    torch.testing.assert_close(got, expected)
    with pytest.raises(ValueError, match="graphs"):
        tree_message(processor, h[:, :1], h[:, None, 1:], edges, graphs="both")


def test_edge_layer_starts_as_the_pretrained_deterministic_edge():
    executor = load_pretrained("binary-tree")
    agent = make_agent("xlvin-b", 4, 3, seed=0)
    with torch.no_grad():
        expected = executor.edge_encoder(torch.tensor([[0.99, 1.0]]))  # (gamma, p = 1)
        got = agent.executor.edge_embeddings(agent.tree_action_features)  # (W, H)
    torch.testing.assert_close(got, expected.expand_as(got))
