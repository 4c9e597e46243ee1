"""XLVIN (cnaplib.agents.xlvin): planning, its fast paths, TransE on the agent, the frozen processor."""

import pytest
import torch

from agents_helpers import dense_tree_executor, random_executor
from cnaplib.agents import XLVIN, make_agent
from cnaplib.weights import load_pretrained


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


def test_root_changes_when_the_transition_of_one_action_changes():
    agent = make_agent("xlvin-r", 4, 3, depth=2, seed=0)
    obs = torch.randn(5, 4)
    with torch.no_grad():
        x = agent.plan(agent.encoder(obs))
        agent.transition.action_in.weight[:, 1] += 0.5  # only the action-1 edges move
        assert torch.all((agent.plan(agent.encoder(obs)) - x).abs().amax(-1) > 1e-4)


def test_plan_takes_another_action_set():
    """plan(z, actions) plans over that action set: it equals the tree grown node by node from
    those actions alone and run by MessagePassing on the dense tree graph. The max over the
    per-action graphs ignores the order of the actions and repeats of one, not which are there."""
    agent = make_agent("xlvin-r", 4, 3, depth=2, seed=0)
    z = agent.encoder(torch.randn(5, 4))
    with torch.no_grad():
        subset = torch.tensor([2, 1])
        one_hot = torch.eye(3)[subset]  # (2, 3)
        levels = [z[:, None, :]]
        for _ in range(agent.depth):  # child j of node i is node i*W + j: z_i + T(z_i, a_j)
            parents = levels[-1]
            children = [parents[:, i] + agent.transition(parents[:, i], a) for i in range(parents.shape[1]) for a in one_hot]
            levels.append(torch.stack(children, dim=1))
        assert [lv.shape[1] for lv in levels] == [1, 2, 4]
        expected = dense_tree_executor(agent.executor, levels, one_hot, len(subset), agent.depth)
        torch.testing.assert_close(agent.plan(z, subset), expected, rtol=1e-5, atol=1e-6)
        full = agent.plan(z)
        torch.testing.assert_close(agent.plan(z, torch.tensor([2, 0, 1])), full)  # another order, the same root
        torch.testing.assert_close(agent.plan(z, torch.tensor([2, 0, 2, 1])), full)  # max: duplicates are idle
        torch.testing.assert_close(agent.plan(z, torch.tensor([1, 2])), agent.plan(z, subset))
        torch.testing.assert_close(agent.plan(z, torch.tensor([0, 0, 1])), agent.plan(z, torch.tensor([1, 0])))
        for other in ([1], [0, 1], [0, 2], [0, 0, 1]):  # another set of actions, of any length: another root
            assert not torch.allclose(agent.plan(z, torch.tensor(other)), full)
            assert not torch.allclose(agent.plan(z, torch.tensor(other)), agent.plan(z, subset))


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
