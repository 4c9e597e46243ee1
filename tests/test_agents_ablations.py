"""The executor ablation's control agents (cnaplib.agents.ablations)."""

import pytest
import torch
from agents_helpers import assert_signature, weights_sha

from cnaplib.agents import AGENTS, XLVIN, PPOBaseline, PPOTransE, PPOWide, XLVINRandomProcessor, make_agent
from cnaplib.agents.ablations import wide_hidden_dim, xlvin_extra_parameters
from cnaplib.weights import load_pretrained

CONTROLS = ("xlvin-r-random", "ppo-transe", "ppo-wide")
SPACES = {"CartPole": (4, 2), "Acrobot": (6, 3), "MountainCarContinuous-10-bins": (2, (10,))}


def trainable(agent) -> int:
    return sum(p.numel() for p in agent.parameters() if p.requires_grad)


def batch(obs_dim, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, obs_dim, generator=g), torch.randn(n, obs_dim, generator=g)


@pytest.mark.parametrize("name", CONTROLS)
@pytest.mark.parametrize("env", list(SPACES))
def test_interface_and_shapes(name, env):
    obs_dim, n_actions = SPACES[env]
    agent = make_agent(name, obs_dim, n_actions, seed=0, device="cpu")
    obs, next_obs = batch(obs_dim, 7)
    dist, value = agent.policy_and_value(obs)
    actions = dist.sample()
    n_logits = n_actions if isinstance(n_actions, int) else sum(n_actions)
    assert value.shape == (7,) and dist.logits.shape[-1] == n_logits
    assert agent.features(agent.encoder(obs)).shape == (7, 50 if name == "ppo-transe" else 100)
    aux = agent.auxiliary_loss(obs, actions, next_obs)
    assert (aux is None) == (name == "ppo-wide")
    agent.on_rollout(obs, actions, next_obs)


def test_random_processor_is_frozen_and_differs_from_the_pretrained():
    random_agent, pretrained = make_agent("xlvin-r-random", 4, 2, seed=0, device="cpu"), make_agent("xlvin-r", 4, 2, seed=0, device="cpu")
    assert isinstance(random_agent, XLVINRandomProcessor) and isinstance(random_agent, XLVIN)
    proc, ref = random_agent.executor.processor, pretrained.executor.processor
    assert not any(p.requires_grad for p in proc.parameters())
    shipped = load_pretrained(AGENTS["xlvin-r"]).processor.state_dict()
    for key, value in proc.state_dict().items():
        assert value.shape == ref.state_dict()[key].shape  # same shape
        assert not torch.allclose(value, shipped[key])  # not the pretrained weights
    assert torch.equal(ref.message.weight, shipped["message.weight"])  # XLVIN-R's own is untouched
    # Every other trainable layer starts as XLVIN-R's of the same seed: only the processor differs.
    same = {k: v for k, v in pretrained.state_dict().items() if not k.startswith(("executor.processor", "executor.edge_layer"))}
    assert all(torch.equal(random_agent.state_dict()[k], v) for k, v in same.items())
    # Frozen in training: a step of the optimiser leaves it as it was.
    before = {k: v.clone() for k, v in proc.state_dict().items()}
    obs, next_obs = batch(4, 16)
    dist, value = random_agent.policy_and_value(obs)
    loss = value.pow(2).mean() - dist.entropy().mean() + random_agent.auxiliary_loss(obs, dist.sample(), next_obs)
    opt = torch.optim.Adam(random_agent.parameters(), lr=0.1)
    loss.backward()
    opt.step()
    assert all(torch.equal(v, before[k]) for k, v in proc.state_dict().items())
    # The processor still passes gradients to the layers before it.
    assert random_agent.executor.input_layer.weight.grad.abs().sum() > 0
    # Different seeds draw different random processors.
    other = make_agent("xlvin-r-random", 4, 2, seed=1, device="cpu").executor.processor
    assert not torch.equal(other.message.weight, proc.message.weight)


def test_ppo_transe_loss_trains_encoder_and_transition():
    agent = make_agent("ppo-transe", 6, 3, seed=0, device="cpu")
    assert isinstance(agent, PPOTransE) and not isinstance(agent, XLVIN) and not hasattr(agent, "executor")
    obs, next_obs = batch(6, 12)
    actions = torch.randint(3, (12,), generator=torch.Generator().manual_seed(1))
    agent.auxiliary_loss(obs, actions, next_obs).backward()
    for module in (agent.encoder, agent.transition):
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in module.parameters())
    assert agent.policy.weight.grad is None  # the heads are not in the TransE loss
    # Its loss is XLVIN's loss on the same weights (same encoder, transition and negatives).
    xlvin = make_agent("xlvin-r", 6, 3, seed=0, device="cpu")
    xlvin.encoder.load_state_dict(agent.encoder.state_dict())
    xlvin.transition.load_state_dict(agent.transition.state_dict())
    fresh = make_agent("ppo-transe", 6, 3, seed=0, device="cpu")
    torch.testing.assert_close(fresh.auxiliary_loss(obs, actions, next_obs), xlvin.auxiliary_loss(obs, actions, next_obs))
    # Encoder and heads start as the baseline's of the same seed.
    ppo = make_agent("ppo", 6, 3, seed=0, device="cpu")
    assert all(torch.equal(fresh.state_dict()[k], v) for k, v in ppo.state_dict().items())


@pytest.mark.parametrize("env", list(SPACES))
def test_ppo_wide_matches_xlvin_parameter_count(env):
    obs_dim, n_actions = SPACES[env]
    counts = {name: trainable(make_agent(name, obs_dim, n_actions, device="cpu")) for name in ("ppo", "xlvin-r", "xlvin-r-random", "ppo-transe", "ppo-wide")}
    print(env, counts)
    wide = make_agent("ppo-wide", obs_dim, n_actions, device="cpu")
    assert isinstance(wide, PPOWide) and wide.policy.in_features == 100
    assert counts["xlvin-r-random"] == counts["xlvin-r"]
    # The closed form of XLVIN's extra parameters agrees with the modules' own count.
    ppo_wide_heads = counts["ppo"] + 50 * (wide.n_actions + 1)
    assert counts["xlvin-r"] - ppo_wide_heads == xlvin_extra_parameters(wide.nvec)
    # ppo-wide is within half a unit of the MLP (2k + 1 parameters) of XLVIN-R, the best a whole h can do.
    gap = abs(counts["ppo-wide"] - counts["xlvin-r"])
    assert gap <= (2 * 50 + 1) / 2
    for h in (wide.wide_hidden - 1, wide.wide_hidden + 1):
        other = PPOWide(obs_dim, n_actions, wide_hidden=h)
        assert abs(trainable(other) - counts["xlvin-r"]) >= gap
    assert wide.wide_hidden == wide_hidden_dim(wide.nvec)
    # Its Encoder and heads start as XLVIN-R's of the same seed.
    xlvin = make_agent("xlvin-r", obs_dim, n_actions, device="cpu")
    for key in ("encoder.net.0.weight", "policy.weight", "value.weight"):
        assert torch.equal(wide.state_dict()[key], xlvin.state_dict()[key])


@pytest.mark.parametrize("name", CONTROLS)
def test_same_seed_same_agent_other_seed_another(name):
    a, b, c = (make_agent(name, 4, 2, seed=s, device="cpu") for s in (5, 5, 6))
    assert weights_sha(a) == weights_sha(b) != weights_sha(c)
    obs, next_obs = batch(4, 9)
    if name != "ppo-wide":  # the same negatives too
        a.on_rollout(obs, torch.zeros(9, dtype=torch.long), next_obs)
        b.on_rollout(obs, torch.zeros(9, dtype=torch.long), next_obs)
        assert torch.equal(a.replay.sample(5), b.replay.sample(5))


def test_existing_agents_unchanged():
    # the initial state dicts (seed 3, CartPole's spaces) as before the controls existed: first
    # recorded as sha256 prefixes, now as signatures that survive last-bit differences between CPU
    # instruction sets (see tests/test_agents_separate.py)
    assert_signature(make_agent("ppo", 4, 2, seed=3, device="cpu"), (1074.387801, 4.221919))
    assert_signature(make_agent("xlvin-r", 4, 2, seed=3, device="cpu"), (2604.358259, 16.589617))
    assert type(make_agent("ppo", 4, 2, device="cpu")) is PPOBaseline and type(make_agent("xlvin-r", 4, 2, device="cpu")) is XLVIN


def test_bad_inputs():
    with pytest.raises(ValueError, match="wide_hidden"):
        PPOWide(4, 2, wide_hidden=0)
    with pytest.raises(ValueError, match="hinge"):
        PPOTransE(4, 2, hinge=0.0)
    with pytest.raises(ValueError, match="name must be one of"):
        make_agent("ppo-narrow", 4, 2)
