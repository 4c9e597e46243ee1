"""make_agent and the agent interface (cnaplib.agents.__init__)."""

import numpy as np
import pytest
import torch

from cnaplib.agents import (
    AGENTS,
    XLVIN,
    Encoder,
    PPOBaseline,
    make_agent,
)
from cnaplib.distributions import FactorisedCategorical


@pytest.mark.parametrize("name", list(AGENTS))
@pytest.mark.parametrize("n_actions", [2, 3])
def test_make_agent_gives_the_interface(name, n_actions):
    agent = make_agent(name, 4, n_actions, depth=2, seed=0)
    dist, value = agent.policy_and_value(np.random.default_rng(0).normal(size=(7, 4)))
    assert isinstance(dist, FactorisedCategorical) and not dist.factorised  # one categorical over the actions
    assert dist.logits.shape == (7, n_actions) and value.shape == (7,)
    obs, actions = torch.randn(7, 4), torch.randint(n_actions, (7,))
    next_obs = obs + 1.0 + torch.rand(7, 4)  # unlike any observation
    weights = {k: v.clone() for k, v in agent.state_dict().items()}
    assert agent.on_rollout(obs, actions, next_obs) is None
    assert all(torch.equal(v, weights[k]) for k, v in agent.state_dict().items())  # on_rollout trains nothing
    aux = agent.auxiliary_loss(obs, actions, obs)
    if name == "ppo-separate":  # SB3's MlpPolicy (cnaplib.agents.separate): no encoder, no TransE
        assert aux is None and not hasattr(agent, "replay")
        assert set(dict(agent.named_children())) == {"actor", "policy", "critic"}
    elif name in ("ppo", "ppo-wide"):  # the baseline, and its parameter-matched twin (cnaplib.agents.ablations)
        assert isinstance(agent, PPOBaseline) and not isinstance(agent, XLVIN) and aux is None
        assert {"encoder", "policy", "value"} <= set(dict(agent.named_children()))
        assert isinstance(agent.encoder, Encoder)
        assert not hasattr(agent, "replay")  # no TransE, so no negatives to keep
    elif name == "ppo-transe":  # the baseline with XLVIN's TransE loss and no tree
        assert isinstance(agent, PPOBaseline) and not isinstance(agent, XLVIN) and not hasattr(agent, "executor")
        assert aux.shape == () and aux.requires_grad and len(agent.replay) == 7
    else:
        assert isinstance(agent, XLVIN) and agent.executor_name == AGENTS[name]
        assert aux.shape == () and aux.requires_grad and len(agent.replay) == 7
        # on_rollout keeps the next observations (not the observations), in order, as TransE negatives
        torch.testing.assert_close(agent.replay.data[:7], next_obs, rtol=0, atol=0)
        assert not agent.replay.data[7:].any()
        negatives = agent.replay.sample(64)
        assert (negatives[:, None] == next_obs[None]).all(-1).any(-1).all()  # drawn from them alone
        agent.on_rollout(obs, actions, obs)  # a second rollout goes after the first
        assert len(agent.replay) == 14
        torch.testing.assert_close(agent.replay.data[:14], torch.cat([next_obs, obs]), rtol=0, atol=0)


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


def test_make_agent_places_the_agent_on_the_device_asked_for(monkeypatch):
    from cnaplib.devices import DEVICE_ENV

    assert next(make_agent("xlvin-r", 4, 2, device="cpu").parameters()).device.type == "cpu"
    assert next(make_agent("ppo", 4, 2, device="auto").parameters()).device.type == ("cuda" if torch.cuda.is_available() else "cpu")
    monkeypatch.setenv(DEVICE_ENV, "cpu")  # the command line's --device reaches agents through it
    assert next(make_agent("ppo", 4, 2).parameters()).device.type == "cpu"
    with pytest.raises(ValueError, match="device must be one of \\['cpu', 'cuda', 'auto'\\], got 'tpu'"):
        make_agent("ppo", 4, 2, device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="'cuda' needs a CUDA GPU"):
            make_agent("ppo", 4, 2, device="cuda")
