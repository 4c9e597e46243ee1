"""CNAP with neighbour sampling (cnaplib.agents.cnap, cnaplib.agents.samplers): trees whose nodes
draw their own children, the six ways of drawing them, and the learnt samplers' gradient."""


import numpy as np
import pytest
import torch

from agents_helpers import K, random_executor
from cnaplib.agents import CNAP, SAMPLERS, XLVIN, Transition, TreeExecutor, all_actions, encode_actions, expand_sampled_tree, make_agent, make_sampler
from cnaplib.ppo import PPOConfig, make_batch, ppo_update

N_BINS, N_DIMS = 5, 3
NVEC = [N_BINS] * N_DIMS


def cnap(sampler="manual-gaussian", *, k=4, depth=1, train_sampler=True, seed=0, layernorm=True):
    return CNAP(7, NVEC, depth=depth, sampler=sampler, n_neighbours=k, train_sampler=train_sampler, seed=seed,
                embedding_dim=K, hidden_dim=8, executor=random_executor(layernorm=layernorm, aggregation="max", seed=1))


def reference_sampled_executor(tree: TreeExecutor, levels, actions, nvec):
    """The processor run node by node, child by child (loops: a reference, not a hot path)."""
    proc = tree.processor
    h = [tree.input_layer(z) for z in levels]
    for level in reversed(range(len(levels) - 1)):
        new = torch.empty_like(h[level])
        b, p, k, _ = actions[level].shape
        for bi in range(b):
            for pi in range(p):
                outs = []
                for ci in range(k):
                    edge = tree.edge_embeddings(encode_actions(actions[level][bi, pi, ci], nvec))
                    child = h[level + 1][bi, pi * k + ci]
                    m = proc.message(torch.cat([h[level][bi, pi], child, edge]))
                    outs.append(proc.norm(h[level][bi, pi] + m))
                new[bi, pi] = torch.stack(outs).amax(0)
        h[level] = new
    return tree.output_layer(h[0][:, 0])


@pytest.mark.parametrize("layernorm", [False, True])
@pytest.mark.parametrize("depth", [1, 2])
def test_sampled_tree_executor_equals_a_node_by_node_reference(depth, layernorm):
    torch.manual_seed(0)
    transition = Transition(K, NVEC)
    tree = TreeExecutor(K, sum(NVEC), random_executor(layernorm=layernorm, seed=2), gamma=0.9)
    g = torch.Generator().manual_seed(0)
    sampler = make_sampler("uniform", embedding_dim=K, n_dims=N_DIMS, n_bins=N_BINS, k=3)
    levels, features, actions = expand_sampled_tree(torch.randn(2, K), transition, lambda p: sampler(p, g),
                                                    lambda a: encode_actions(a, NVEC), depth)
    assert [tuple(z.shape) for z in levels] == [(2, 3**level, K) for level in range(depth + 1)]
    fast = tree.forward_sampled(levels, features)
    slow = reference_sampled_executor(tree, levels, actions, NVEC)
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-6)


def test_the_same_children_everywhere_give_xlvins_tree():
    """Where every node draws the same K actions, CNAP's sampled tree is XLVIN's tree of those actions."""
    agent = cnap(k=4, depth=2)
    fixed = torch.tensor([[0, 1, 2], [4, 4, 4], [2, 0, 3], [1, 1, 0]])
    agent.draw = lambda parents: fixed.expand(*parents.shape[:2], *fixed.shape)
    z = torch.randn(5, K)
    xlvin_view = XLVIN.plan(agent, z, fixed)
    torch.testing.assert_close(agent.plan(z), xlvin_view, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("sampler", ["manual-gaussian", "learnt-sampling"])
@pytest.mark.parametrize("depth", [1, 2])
def test_implicit_leaves_give_the_materialised_sampled_tree(depth, sampler):
    """plan() keeps the leaves implicit; plan(return_tree=True) builds them: the same X and gradients."""
    agent = cnap(sampler, depth=depth)
    z = torch.randn(5, K)
    state = agent.sample_generator.get_state()
    fast = agent.plan(z)
    agent.sample_generator.set_state(state)
    slow = agent.plan(z, return_tree=True)[0]
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-6)
    grads = []
    for out in (fast, slow):
        agent.zero_grad()
        out.pow(2).sum().backward()
        grads.append([p.grad.clone() for p in agent.transition.parameters()] + [agent.executor.edge_layer.weight.grad.clone()])
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_compiled_rollout_planning_equals_eager_and_follows_parameter_updates():
    agent = cnap("learnt-sampling")
    z = torch.randn(1, K)
    state = agent.sample_generator.get_state()
    with torch.no_grad():
        eager = agent.plan(z)
    agent.compile_planning()
    agent.sample_generator.set_state(state)
    with torch.no_grad():
        torch.testing.assert_close(agent.plan(z), eager, rtol=1e-5, atol=1e-6)
        agent.transition.out.weight.add_(0.1)  # the compiled planner reads the parameters as they are now
        agent.sample_generator.set_state(state)
        updated = agent._plan_leaves([z[:, None, :]], [], agent.draw(z[:, None, :]))  # eager
        agent.sample_generator.set_state(state)
        torch.testing.assert_close(agent.plan(z), updated, rtol=1e-5, atol=1e-6)
        assert not torch.allclose(updated, eager)
    with torch.no_grad():
        assert agent.plan(torch.randn(3, K)).shape == (3, K)  # other batch sizes stay eager
    assert agent.plan(z).requires_grad  # and so does anything that needs a gradient


def test_cnaps_one_hot_codes_are_encode_actions():
    agent = cnap()
    actions = torch.randint(N_BINS, (4, 2, 3, N_DIMS))
    assert torch.equal(agent._encode(actions), encode_actions(actions, NVEC))


def test_manual_gaussian_in_place_draw_is_the_generic_gaussian_draw():
    from cnaplib.agents.samplers import ManualGaussianSampler, _GaussianSampler

    s = ManualGaussianSampler(N_DIMS, N_BINS, 7)
    z = torch.randn(3, 2, K)
    fast = s(z, torch.Generator().manual_seed(1))
    assert torch.equal(fast, _GaussianSampler.forward(s, z, torch.Generator().manual_seed(1)))


@pytest.mark.parametrize("name", [s for s in SAMPLERS if s != "expand-all"])
def test_samplers_draw_k_valid_actions_per_node_reproducibly(name):
    agent = cnap(name, k=6)
    z = torch.randn(4, 3, K)
    a = agent.sampler(z, torch.Generator().manual_seed(5))
    assert a.shape == (4, 3, 6, N_DIMS) and a.dtype == torch.long
    assert int(a.min()) >= 0 and int(a.max()) < N_BINS
    assert torch.equal(a, agent.sampler(z, torch.Generator().manual_seed(5)))
    assert not torch.equal(a, agent.sampler(z, torch.Generator().manual_seed(6)))


@pytest.mark.parametrize("name", ["manual-gaussian", "learnt-gaussian", "learnt-sampling", "reuse-policy", "uniform"])
def test_log_prob_is_the_law_of_the_draws(name):
    """exp(log_prob) sums to 1 over all N^D joint actions, and its marginals are the draws' frequencies."""
    agent = cnap(name, k=20_000)
    with torch.no_grad():
        for p in agent.parameters():
            p.add_(0.3 * torch.randn_like(p))  # away from a near-uniform start
    z = torch.randn(K)
    joint = all_actions(NVEC)  # (N^D, D)
    log_q = agent.sampler.log_prob(z, joint).detach()
    torch.testing.assert_close(float(log_q.exp().sum()), 1.0, rtol=0, atol=1e-4)
    draws = agent.sampler(z[None, None], torch.Generator().manual_seed(0))[0, 0]  # (K, D)
    for d in range(N_DIMS):
        marginal = torch.zeros(N_BINS).index_add_(0, joint[:, d], log_q.exp())
        freq = torch.bincount(draws[:, d], minlength=N_BINS).float() / len(draws)
        torch.testing.assert_close(freq, marginal, atol=0.015, rtol=0)


def test_manual_gaussian_is_the_original_codes_truncated_normal():
    """round(N((N-1)/2, N/4)) clipped, ours, against floor(N(N/2, N/4)) clipped, the original's."""
    n = 11
    sampler = make_sampler("manual-gaussian", embedding_dim=K, n_dims=1, n_bins=n, k=200_000)
    ours = sampler(torch.zeros(1, 1, K), torch.Generator().manual_seed(0)).flatten()
    rng = np.random.default_rng(0)
    original = np.clip(np.trunc(rng.normal(n / 2, n / 4, 200_000)), 0, n - 1).astype(int)  # .to(long) truncates
    np.testing.assert_allclose(np.bincount(ours.numpy(), minlength=n) / 2e5, np.bincount(original, minlength=n) / 2e5, atol=0.005)


@pytest.mark.parametrize("name", ["learnt-gaussian", "learnt-sampling"])
def test_learnt_samplers_get_a_gradient_only_when_trained(name):
    obs, next_obs = torch.randn(16, 7), torch.randn(16, 7)
    actions = torch.randint(N_BINS, (16, N_DIMS))
    for train in (True, False):
        agent = cnap(name, train_sampler=train)
        agent.auxiliary_loss(obs, actions, next_obs).backward()
        grads = [p.grad for p in agent.sampler.parameters()]
        if train:
            assert all(g is not None and float(g.abs().sum()) > 0 for g in grads)
        else:
            assert all(g is None or float(g.abs().sum()) == 0 for g in grads)
        assert agent.encoder.net[0].weight.grad is not None  # TransE still trains the encoder


@pytest.mark.parametrize("name", ["learnt-gaussian", "learnt-sampling"])
def test_a_trained_sampler_learns_to_propose_the_actions_taken(name):
    agent = cnap(name)
    obs = torch.randn(64, 7)
    target = torch.tensor([4, 0, 2])
    actions = target.expand(64, N_DIMS)
    z = agent.encoder(obs).detach()
    before = float(agent.sampler.log_prob(z, actions).mean().detach())
    opt = torch.optim.Adam(agent.sampler.parameters(), lr=0.05)
    for _ in range(100):
        opt.zero_grad()
        agent.sampler.loss(z, actions).backward()
        opt.step()
    after = float(agent.sampler.log_prob(z, actions).mean().detach())
    assert after > before + 1.0
    draws = agent.sampler(z[:1, None], torch.Generator().manual_seed(0))[0, 0]
    assert float((draws == target).float().mean()) > 0.5


def test_reuse_policy_reads_the_policy_head_and_owns_no_weights():
    agent = cnap("reuse-policy")
    assert list(agent.sampler.parameters()) == []
    assert not any(name.startswith("sampler.") for name in agent.state_dict())
    z = torch.randn(2, 1, K)
    before = agent.sampler.logits(z)
    with torch.no_grad():
        agent.policy.weight[:, :K] += 1.0
    assert not torch.allclose(before, agent.sampler.logits(z))


def test_a_ppo_update_trains_transition_executor_layers_and_a_learnt_sampler():
    agent = cnap("learnt-sampling")
    from cnaplib.ppo import Rollout

    t, n = 8, 2
    rollout = Rollout(obs=torch.randn(t, n, 7), actions=torch.randint(N_BINS, (t, n, N_DIMS)), logprobs=torch.full((t, n), -4.0),
                      rewards=torch.randn(t, n), values=torch.zeros(t, n), next_obs=torch.randn(t, n, 7),
                      next_values=torch.zeros(t, n), terminated=torch.zeros(t, n, dtype=torch.bool),
                      truncated=torch.zeros(t, n, dtype=torch.bool))
    config = PPOConfig.mujoco(total_steps=16, steps_per_rollout=8, minibatch_size=8, ppo_epochs=1)
    watched = {name: p.detach().clone() for name, p in agent.named_parameters() if p.requires_grad}
    ppo_update(agent, torch.optim.Adam(agent.parameters(), lr=1e-2), make_batch(rollout, config), config,
               generator=torch.Generator().manual_seed(0))
    changed = {name for name, p in agent.named_parameters() if p.requires_grad and not torch.equal(p, watched[name])}
    for prefix in ("encoder.", "transition.", "executor.input_layer", "executor.edge_layer", "executor.output_layer", "sampler.head", "policy", "value"):
        assert any(name.startswith(prefix) for name in changed), prefix
    assert not any(name.startswith("executor.processor") for name in changed)  # frozen


def test_one_seed_one_tree_and_plan_differs_between_draws():
    a, b = cnap(seed=3), cnap(seed=3)
    z = torch.randn(4, K)
    torch.testing.assert_close(a.plan(z), b.plan(z))
    assert not torch.allclose(a.plan(z), a.plan(z))  # a fresh tree per pass


def test_expand_all_is_xlvins_full_tree_and_is_refused_where_too_big():
    agent = cnap("expand-all")
    assert agent.sampler is None and agent.width == N_BINS**N_DIMS
    with pytest.raises(ValueError, match="expand-all.*11\\^6.*MAX_TREE_WIDTH"):
        CNAP(7, [11] * 6, sampler="expand-all", executor=random_executor(), embedding_dim=K)


@pytest.mark.parametrize("kwargs, match", [
    (dict(n_neighbours=0), "n_neighbours"),
    (dict(sampler="gaussian"), "sampler must be one of"),
    (dict(n_actions=[1, 1]), "at least 2 bins"),
    (dict(n_actions=[3, 4]), "same number of bins"),
])
def test_bad_input_is_refused_by_name(kwargs, match):
    args = dict(n_actions=NVEC, sampler="manual-gaussian", n_neighbours=4)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        CNAP(7, args.pop("n_actions"), executor=random_executor(), embedding_dim=K, **args)


def test_make_agent_builds_cnap_r_with_the_mujoco_executor():
    agent = make_agent("cnap-r", 17, [11] * 6, sampler="learnt-gaussian", n_neighbours=10, embedding_dim=64, hidden_dim=64)
    assert isinstance(agent, CNAP) and agent.executor_name == "erdos-renyi-mujoco"
    dist, value = agent.policy_and_value(torch.randn(3, 17))
    assert dist.sample().shape == (3, 6) and value.shape == (3,)
