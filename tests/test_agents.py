"""The agents: action codes, TransE, the latent tree and its executor, the agent interface."""

import numpy as np
import pytest
import torch

from cnaplib.agents import (
    AGENTS,
    XLVIN,
    Encoder,
    PPOBaseline,
    ReplayBuffer,
    Transition,
    TreeExecutor,
    all_actions,
    encode_actions,
    expand_tree,
    latent_tree,
    make_agent,
    transe_loss,
    tree_message,
)
from cnaplib.executor import ExecutorConfig, ValueIterationExecutor
from cnaplib.weights import load_pretrained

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


# --------------------------------------------------------------------------------------------
# Actions
# --------------------------------------------------------------------------------------------


def test_encode_actions_discrete_and_multidiscrete():
    np.testing.assert_array_equal(encode_actions(torch.tensor([2, 0]), [3]), [[0, 0, 1], [1, 0, 0]])
    got = encode_actions(torch.tensor([[1, 0], [0, 3]]), [2, 4])  # (B, D) -> (B, 2 + 4)
    np.testing.assert_array_equal(got, [[0, 1, 1, 0, 0, 0], [1, 0, 0, 0, 0, 1]])
    assert encode_actions(torch.tensor([[1.0, 0.0]]), [2, 4]).shape == (1, 6)  # float actions of a rollout buffer
    assert encode_actions(torch.zeros(5, 7, dtype=torch.long), [2]).shape == (5, 7, 2)
    with pytest.raises(ValueError, match="nvec"):
        encode_actions(torch.tensor([3]), [3])
    with pytest.raises(ValueError, match="last dimension"):
        encode_actions(torch.tensor([1, 0, 1]), [2, 2])
    with pytest.raises(ValueError, match="nvec"):
        encode_actions(torch.tensor([0]), [0])


def test_all_actions():
    np.testing.assert_array_equal(all_actions([3]), [0, 1, 2])
    np.testing.assert_array_equal(all_actions([2, 3]), [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]])


# --------------------------------------------------------------------------------------------
# TransE and the replay buffer
# --------------------------------------------------------------------------------------------


def test_transe_loss_zero_for_a_perfect_model_with_far_negatives():
    z_next = torch.zeros(4, K)
    negatives = torch.full((4, K), 1.0)  # squared distance 6 > hinge 1
    assert transe_loss(z_next.clone(), z_next, negatives, hinge=1.0).item() == 0.0


def test_transe_loss_positive_for_a_wrong_model():
    z_next = torch.zeros(4, K)
    negatives = torch.full((4, K), 1.0)
    z_pred = z_next.clone()
    z_pred[:, 0] = 0.5  # squared error 0.25 on every row
    assert transe_loss(z_pred, z_next, negatives).item() == pytest.approx(0.25)


def test_transe_hinge_pushes_close_negatives_away():
    z_next = torch.zeros(4, K)
    close = torch.zeros(4, K)
    close[:, 0] = 0.5  # squared distance 0.25 < hinge 1: pays 0.75
    assert transe_loss(z_next.clone(), z_next, close, hinge=1.0).item() == pytest.approx(0.75)
    assert transe_loss(z_next.clone(), z_next, z_next.clone(), hinge=2.0).item() == pytest.approx(2.0)
    with pytest.raises(ValueError, match="hinge"):
        transe_loss(z_next, z_next, close, hinge=0.0)


def test_auxiliary_loss_zero_for_a_perfect_transition_and_far_negatives():
    agent = make_agent("xlvin-r", 4, 2, seed=0)
    with torch.no_grad():  # T(z, a) = 0, and the environment does not move: a perfect model
        agent.transition.net[-1].weight.zero_()
        agent.transition.net[-1].bias.zero_()
    obs = torch.randn(16, 4)
    agent.on_rollout(obs, None, obs + 100.0)  # negatives far from every z(s')
    assert agent.auxiliary_loss(obs, torch.randint(2, (16,)), obs).item() == 0.0
    agent.on_rollout(obs, None, obs)  # the buffer now also holds s' itself: close negatives
    assert agent.auxiliary_loss(obs, torch.randint(2, (16,)), obs).item() > 0.0


def test_replay_buffer_ring_and_seeded_sampling():
    buf = ReplayBuffer(obs_dim=1, capacity=5, seed=0)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    buf.add(torch.arange(3.0)[:, None])
    buf.add(torch.arange(3.0, 8.0)[:, None])  # 0..7 into 5 slots: 3..7 remain
    assert len(buf) == 5
    assert sorted(buf.data[:, 0].tolist()) == [3, 4, 5, 6, 7]
    draws = buf.sample(200)[:, 0]
    assert set(draws.tolist()) == {3, 4, 5, 6, 7}
    same = ReplayBuffer(obs_dim=1, capacity=5, seed=0)
    same.add(torch.arange(3.0)[:, None])
    same.add(torch.arange(3.0, 8.0)[:, None])
    torch.testing.assert_close(same.sample(200)[:, 0], draws)  # one seed, one sequence of negatives
    at_once = ReplayBuffer(obs_dim=1, capacity=5, seed=0)
    at_once.add(torch.arange(8.0)[:, None])  # more than capacity in one go: the last 5 stay
    assert sorted(at_once.data[:, 0].tolist()) == [3, 4, 5, 6, 7] and len(at_once) == 5
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(1, capacity=0)


# --------------------------------------------------------------------------------------------
# The latent tree
# --------------------------------------------------------------------------------------------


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


def test_root_changes_when_the_transition_of_one_action_changes():
    agent = make_agent("xlvin-r", 4, 3, depth=2, seed=0)
    obs = torch.randn(5, 4)
    with torch.no_grad():
        x = agent.plan(agent.encoder(obs))
        agent.transition.action_in.weight[:, 1] += 0.5  # only the action-1 edges move
        assert torch.all((agent.plan(agent.encoder(obs)) - x).abs().amax(-1) > 1e-4)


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


def test_plan_takes_another_action_set():
    agent = make_agent("xlvin-r", 4, 3, depth=2, seed=0)
    z = agent.encoder(torch.randn(5, 4))
    with torch.no_grad():
        torch.testing.assert_close(agent.plan(z, torch.tensor([0, 1, 2])), agent.plan(z))
        torch.testing.assert_close(agent.plan(z, torch.tensor([2, 0, 2, 1])), agent.plan(z))  # max: duplicates are idle
        assert not torch.allclose(agent.plan(z, torch.tensor([0, 1])), agent.plan(z))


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


@pytest.mark.parametrize("graphs", ["per-action", "joint"])
@pytest.mark.parametrize("aggregation", ["sum", "max"])
@pytest.mark.parametrize("layernorm", [False, True])
def test_tree_executor_equals_message_passing_on_the_dense_tree(graphs, aggregation, layernorm):
    width, depth = 3, 2
    _, tree, actions, levels = small_tree(width, depth, layernorm=layernorm, aggregation=aggregation, graphs=graphs)
    with torch.no_grad():
        torch.testing.assert_close(tree(levels, actions), dense_tree_executor(tree, levels, actions, width, depth), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("graphs", ["per-action", "joint"])
@pytest.mark.parametrize("aggregation", ["sum", "max"])
@pytest.mark.parametrize("layernorm", [False, True])
@pytest.mark.parametrize("depth", [1, 3])
def test_implicit_leaves_give_the_materialised_tree(depth, layernorm, aggregation, graphs):
    """The fast path (leaves never built, batch in chunks) equals the tree built node by node:
    the root's X and the gradient of every parameter."""
    agent = XLVIN(4, [3, 2], depth=depth, executor=random_executor(layernorm, aggregation, hidden_dim=5), graphs=graphs, seed=0)
    z = torch.randn(7, agent.encoder.net[-1].out_features)

    def root_and_grads(fast):
        agent.zero_grad()
        x = agent.plan(z) if fast else agent.plan(z, return_tree=True)[0]
        (x * torch.linspace(-1, 1, x.shape[-1])).sum().backward()
        return x.detach(), {n: p.grad.clone() for n, p in agent.named_parameters() if p.grad is not None}

    x_fast, g_fast = root_and_grads(True)
    x_tree, g_tree = root_and_grads(False)
    torch.testing.assert_close(x_fast, x_tree, rtol=1e-5, atol=1e-6)
    assert g_fast.keys() == g_tree.keys() and "transition.net.4.weight" in g_fast
    for name in g_tree:
        torch.testing.assert_close(g_fast[name], g_tree[name], rtol=1e-4, atol=1e-5, msg=lambda m: f"{name}: {m}")


def test_plan_in_chunks_equals_one_observation_at_a_time(monkeypatch):
    import cnaplib.agents

    monkeypatch.setattr(cnaplib.agents.xlvin, "TREE_CHUNK_LEAVES", 2 * 9)  # 2 observations of 9 leaves per chunk
    agent = make_agent("xlvin-r", 4, 3, depth=2, seed=0)
    z = agent.encoder(torch.randn(5, 4))
    with torch.no_grad():
        torch.testing.assert_close(agent.plan(z), torch.cat([agent.plan(zi[None]) for zi in z]))
        assert agent.plan(z[:0]).shape == (0, z.shape[1])


def test_compiled_planning_equals_eager_and_follows_parameter_updates():
    agent = make_agent("xlvin-r", 4, 3, depth=2, seed=0)
    obs = torch.randn(6, 4)
    agent.compile_planning()
    opt = torch.optim.SGD([p for p in agent.parameters() if p.requires_grad], lr=0.5)
    for _ in range(2):  # compiled (no grad) against eager (grad) before and after an update
        with torch.no_grad():
            compiled = agent.features(agent.encoder(obs))
        eager = agent.features(agent.encoder(obs))
        torch.testing.assert_close(compiled, eager, rtol=1e-5, atol=1e-6)
        opt.zero_grad()
        eager.square().sum().backward()
        opt.step()
    assert not torch.allclose(compiled, agent.features(agent.encoder(obs)))  # the update was seen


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


def test_tree_of_one_observation_matches_the_batched_agent():
    agent = make_agent("xlvin-b", 4, 2, depth=2, seed=0)
    obs = np.array([0.01, -0.2, 0.03, 0.1], dtype=np.float32)
    t = latent_tree(agent, obs)
    with torch.no_grad():
        z = agent.encoder(torch.as_tensor(obs)[None])
        np.testing.assert_allclose(t.z[0], z[0].numpy(), rtol=1e-6)
        np.testing.assert_allclose(t.output, agent.plan(z)[0].numpy(), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="XLVIN"):
        latent_tree(make_agent("ppo", 4, 2), obs)


# --------------------------------------------------------------------------------------------
# The frozen processor and gradients
# --------------------------------------------------------------------------------------------


def test_pretrained_processor_is_frozen_and_passes_gradients():
    agent = make_agent("xlvin-r", 4, 2, depth=2, seed=0)
    pretrained = load_pretrained("erdos-renyi-20x8").processor.state_dict()
    assert all(not p.requires_grad for p in agent.executor.processor.parameters())
    opt = torch.optim.Adam([p for p in agent.parameters() if p.requires_grad], lr=1e-2)
    obs = torch.randn(32, 4)
    actions = torch.randint(2, (32,))
    agent.on_rollout(obs, actions, obs + 0.1)
    for _ in range(2):
        dist, value = agent.policy_and_value(obs)
        loss = -dist.log_prob(actions).mean() + value.pow(2).mean() + agent.auxiliary_loss(obs, actions, obs + 0.1)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert all(p.grad is None for p in agent.executor.processor.parameters())
    for name, p in agent.executor.processor.state_dict().items():
        torch.testing.assert_close(p, pretrained[name], rtol=0, atol=0)
    for module in (agent.executor.input_layer, agent.executor.edge_layer, agent.executor.output_layer, agent.encoder.net[0], agent.transition.state_in):
        assert module.weight.grad is not None and module.weight.grad.abs().sum() > 0


def test_edge_layer_starts_as_the_pretrained_deterministic_edge():
    executor = load_pretrained("binary-tree")
    agent = make_agent("xlvin-b", 4, 3, seed=0)
    with torch.no_grad():
        expected = executor.edge_encoder(torch.tensor([[0.99, 1.0]]))  # (gamma, p = 1)
        got = agent.executor.edge_embeddings(agent.tree_action_features)  # (W, H)
    torch.testing.assert_close(got, expected.expand_as(got))


# --------------------------------------------------------------------------------------------
# Agents
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(AGENTS))
@pytest.mark.parametrize("n_actions", [2, 3])
def test_make_agent_gives_the_interface(name, n_actions):
    agent = make_agent(name, 4, n_actions, depth=2, seed=0)
    dist, value = agent.policy_and_value(np.random.default_rng(0).normal(size=(7, 4)))
    assert isinstance(dist, torch.distributions.Categorical)
    assert dist.logits.shape == (7, n_actions) and value.shape == (7,)
    obs, actions = torch.randn(7, 4), torch.randint(n_actions, (7,))
    assert agent.on_rollout(obs, actions, obs) is None
    aux = agent.auxiliary_loss(obs, actions, obs)
    if name == "ppo":
        assert isinstance(agent, PPOBaseline) and not isinstance(agent, XLVIN) and aux is None
        assert set(dict(agent.named_children())) == {"encoder", "policy", "value"}
        assert isinstance(agent.encoder, Encoder)
    else:
        assert isinstance(agent, XLVIN) and agent.executor_name == AGENTS[name]
        assert aux.shape == () and aux.requires_grad and len(agent.replay) == 7


def test_make_agent_rejects_unknown_names_and_bad_arguments():
    with pytest.raises(ValueError, match="name must be one of"):
        make_agent("xlvin", 4, 2)
    with pytest.raises(ValueError) as err:
        make_agent("a2c", 4, 2)
    assert "'a2c'" in str(err.value) and all(n in str(err.value) for n in AGENTS)
    with pytest.raises(ValueError, match="depth"):
        make_agent("xlvin-r", 4, 2, depth=0)
    with pytest.raises(ValueError, match="n_actions"):
        make_agent("ppo", 4, 0)
    with pytest.raises(ValueError, match="graphs"):
        make_agent("xlvin-r", 4, 2, graphs="dense")


@pytest.mark.parametrize("name", list(AGENTS))
def test_make_agent_is_deterministic_with_a_seed(name):
    rng_before = torch.get_rng_state()
    a, b, c = (make_agent(name, 4, 2, depth=2, seed=s) for s in (3, 3, 4))
    torch.testing.assert_close(torch.get_rng_state(), rng_before)  # the global generator is left alone
    for key, value in a.state_dict().items():
        torch.testing.assert_close(value, b.state_dict()[key])
    assert any(not torch.equal(v, c.state_dict()[k]) for k, v in a.state_dict().items())
    obs = torch.randn(9, 4)
    actions = torch.randint(2, (9,))
    for agent in (a, b):
        agent.on_rollout(obs, actions, torch.randn(50, 4, generator=torch.Generator().manual_seed(0)))
    torch.testing.assert_close(a.policy_and_value(obs)[0].logits, b.policy_and_value(obs)[0].logits)
    if name != "ppo":  # the same negatives
        torch.testing.assert_close(a.auxiliary_loss(obs, actions, obs), b.auxiliary_loss(obs, actions, obs))


def test_initial_weights_do_not_depend_on_the_thread_count():
    # Orthogonal initialisation goes through a QR decomposition whose rounding depends on the
    # number of threads; RL turns that last bit into a different run.
    before = torch.get_num_threads()
    weights = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            agent = make_agent("xlvin-r", 6, 3, depth=1, seed=0)
            weights.append([p.detach().clone() for p in agent.state_dict().values()])
    finally:
        torch.set_num_threads(before)
    assert all(torch.equal(a, b) for a, b in zip(*weights))


def test_conv_encoder_reads_images_and_their_flat_copies():
    agent = make_agent("xlvin-r", 3 * 8 * 8, 8, seed=0, encoder_shape=(3, 8, 8))
    images = torch.rand(5, 3, 8, 8)
    dist, value = agent.policy_and_value(images)
    assert dist.logits.shape == (5, 8) and value.shape == (5,)
    torch.testing.assert_close(agent.encoder(images), agent.encoder(images.flatten(1)))  # replay negatives are flat
    # Translation equivariance of the convolutions: shifting the picture shifts the feature maps.
    conv = agent.encoder.net[:4]
    shifted = torch.roll(images, 1, dims=-1)
    inner = (slice(None), slice(None), slice(None), slice(3, 6))  # columns whose view meets neither edge nor the wrap
    torch.testing.assert_close(conv(shifted)[inner], torch.roll(conv(images), 1, dims=-1)[inner])
    agent.auxiliary_loss(images, dist.sample(), images).backward()  # TransE through the conv encoder
    assert agent.encoder.net[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="encoder_shape"):
        make_agent("ppo", 100, 8, encoder_shape=(3, 8, 8))
