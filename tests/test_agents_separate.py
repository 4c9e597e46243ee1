"""Agents with a separate critic (cnaplib.agents.separate): ppo-separate and xlvin-*-separate."""

import math

import pytest
import torch

from agents_helpers import assert_signature, weights_sha

from cnaplib.agents import AGENTS, SeparatePPO, SeparateXLVIN, make_agent

SEPARATE = ("ppo-separate", "xlvin-r-separate", "xlvin-b-separate")

# agents_helpers.weights_signature of the initial state_dict of make_agent(name, obs, n_actions, seed=seed).
# First recorded as sha256 prefixes before cnaplib/agents/separate.py existed (adding agents must not
# change the weights one seed gives the existing ones); those hashes held on every machine until
# one with another instruction set (AVX2, no AVX-512) gave the same weights to about 1e-6, so the
# bytes differed. The signatures below were taken at 5bd72f4, whose weights CI had just found
# byte-equal to the recorded ones, and compare to a tolerance that last-bit differences pass.
WEIGHTS_BEFORE = {
    ("ppo", 4, 2, 0): (1082.079987, 24.562403),
    ("ppo", 2, (10,), 7): (1060.100743, 7.216243),
    ("xlvin-r", 4, 2, 0): (2606.103828, 57.614825),
    ("xlvin-r", 6, 3, 7): (2642.867029, 5.057065),
    ("xlvin-b", 2, (10,), 0): (2673.524629, 3.159664),
    ("cnap-r", 6, 3, 0): (5253.488402, -84.418201),
}


@pytest.mark.parametrize("key", list(WEIGHTS_BEFORE))
def test_existing_agents_keep_their_initial_weights(key):
    name, obs_dim, n_actions, seed = key
    assert_signature(make_agent(name, obs_dim, n_actions, seed=seed, device="cpu"), WEIGHTS_BEFORE[key])


@pytest.mark.parametrize("name", SEPARATE)
@pytest.mark.parametrize("n_actions", [3, (4, 5)])
def test_shapes_discrete_and_multidiscrete(name, n_actions):
    agent = make_agent(name, 6, n_actions, seed=0, device="cpu")
    dist, value = agent.policy_and_value(torch.randn(7, 6))
    assert value.shape == (7,)
    actions = dist.sample()
    assert actions.shape == ((7,) if isinstance(n_actions, int) else (7, 2))
    assert dist.log_prob(actions).shape == (7,) and dist.entropy().shape == (7,)


def test_ppo_separate_is_sb3s_mlp_policy():
    # Independent reference: SB3's own default MlpPolicy on the same spaces has the same layers.
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3.common.policies import ActorCriticPolicy

    sb3 = ActorCriticPolicy(gym.spaces.Box(-1, 1, (6,)), gym.spaces.Discrete(3), lambda _: 3e-4)
    ours = SeparatePPO(6, 3)
    shapes = lambda m: sorted(tuple(p.shape) for p in m.parameters())  # noqa: E731
    assert shapes(ours) == shapes(sb3)
    assert sum(p.numel() for p in ours.parameters()) == sum(p.numel() for p in sb3.parameters())
    assert [type(m) for m in ours.actor] == [type(m) for m in sb3.mlp_extractor.policy_net]


def test_orthogonal_init_gains():
    # An orthogonal matrix times a gain has every singular value equal to that gain.
    agent = SeparatePPO(8, 3, seed=1)
    expected = [(agent.actor[0], math.sqrt(2)), (agent.actor[2], math.sqrt(2)), (agent.policy, 0.01),
                (agent.critic.trunk[0], math.sqrt(2)), (agent.critic.trunk[2], math.sqrt(2)), (agent.critic.out, 1.0)]
    for layer, gain in expected:
        s = torch.linalg.svdvals(layer.weight.detach())
        assert torch.allclose(s, torch.full_like(s, gain), rtol=1e-4), (layer, s)
        assert torch.count_nonzero(layer.bias) == 0


@pytest.mark.parametrize("name", SEPARATE)
def test_value_and_policy_losses_train_disjoint_parameters(name):
    agent = make_agent(name, 4, 2, seed=0, device="cpu")
    obs = torch.randn(9, 4)
    critic = {id(p) for p in agent.critic.parameters()}
    dist, value = agent.policy_and_value(obs)
    value.pow(2).mean().backward(retain_graph=True)
    for p in agent.parameters():
        reached = p.grad is not None and bool(p.grad.abs().sum() > 0)
        assert reached == (id(p) in critic), "the value loss must reach the critic and only the critic"
    agent.zero_grad(set_to_none=True)
    dist.log_prob(dist.sample()).sum().backward()
    assert all(p.grad is None for p in agent.critic.parameters()), "the policy loss reached the critic"
    assert agent.policy.weight.grad is not None and agent.policy.weight.grad.abs().sum() > 0


def test_xlvin_separate_shares_xlvins_initial_weights_but_the_value_head():
    for seed in (0, 3):
        plain = make_agent("xlvin-r", 4, 2, seed=seed, device="cpu").state_dict()
        separate = make_agent("xlvin-r-separate", 4, 2, seed=seed, device="cpu").state_dict()
        assert set(plain) - set(separate) == {"value.weight", "value.bias"}
        assert all(k.startswith("critic.") for k in set(separate) - set(plain))
        assert all(torch.equal(plain[k], separate[k]) for k in plain if not k.startswith("value."))
    agent = make_agent("xlvin-b-separate", 4, 2, seed=0, device="cpu")
    assert isinstance(agent, SeparateXLVIN) and agent.executor_name == AGENTS["xlvin-b-separate"]


@pytest.mark.parametrize("name", SEPARATE)
def test_determinism_by_seed(name):
    a, b, c = (weights_sha(make_agent(name, 4, 2, seed=s, device="cpu")) for s in (5, 5, 6))
    assert a == b != c


def test_ppo_separate_learns_a_value_regression():
    # The critic alone fits V(s) = s_0 (a sanity check that it is trainable as PPO will train it).
    agent = SeparatePPO(3, 2, seed=0)
    opt = torch.optim.Adam(agent.critic.parameters(), lr=1e-2)
    obs = torch.randn(256, 3, generator=torch.Generator().manual_seed(0))
    for _ in range(300):
        loss = (agent.policy_and_value(obs)[1] - obs[:, 0]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.01


def test_bad_hidden_dim():
    with pytest.raises(ValueError, match="hidden_dim"):
        SeparatePPO(4, 2, hidden_dim=0)


def test_separate_ppo_config_caps_the_passes_over_a_rollout():
    from cnaplib.agents.separate import MAX_EPOCHS_PER_ROLLOUT, separate_ppo_config
    from cnaplib.ppo import PPOConfig

    cartpole = PPOConfig.dissertation("CartPole-v1")  # one rollout, 100 one-epoch updates
    tuned = separate_ppo_config(cartpole)
    assert (tuned.updates_per_rollout, tuned.ppo_epochs) == (MAX_EPOCHS_PER_ROLLOUT, 1) == (5, 1)
    assert {k: v for k, v in tuned.params().items() if k != "updates_per_rollout"} == \
        {k: v for k, v in cartpole.params().items() if k != "updates_per_rollout"}
    acrobot = PPOConfig.dissertation("Acrobot-v1")  # one update of 5 epochs: already within the cap
    assert separate_ppo_config(acrobot) == acrobot
