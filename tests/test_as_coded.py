"""The as-coded protocol (cnaplib.as_coded) and its experiments (cnaplib.experiments.as_coded)."""

from __future__ import annotations

import dataclasses
import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from cnaplib import as_coded
from cnaplib.as_coded import AS_CODED, AS_CODED_PPO, Protocol, RunningEvaluator, build_agent, train_as_coded
from cnaplib.ppo import PPOConfig, ppo_update, train

CARTPOLE_200 = {"max_episode_steps": 200}


def test_default_protocol_is_our_train_bit_for_bit():
    from cnaplib.agents import make_agent

    config = PPOConfig.dissertation("CartPole-v1", updates_per_rollout=3)
    torch.manual_seed(0)
    ours = train(make_agent("xlvin-r", 4, 2, seed=0), "CartPole-v1", config, seed=0, eval_every_update=True,
                 eval_episodes=10, progress=False, env_kwargs=CARTPOLE_200)
    torch.manual_seed(0)
    agent = build_agent("xlvin-r", "CartPole-v1", CARTPOLE_200, Protocol(), depth=1, seed=0)
    coded = train_as_coded(agent, "CartPole-v1", config, Protocol(), seed=0, eval_episodes=10, env_kwargs=CARTPOLE_200)
    assert coded.eval_means == ours.eval_means and coded.final == ours.final
    assert coded.episode_returns == ours.episode_returns and coded.losses == ours.losses


def test_drop_last_is_an_extension_and_drops_the_short_minibatch():
    assert "drop_last" not in PPOConfig().params()  # old run specs keep their parameters
    assert PPOConfig(drop_last=True).params()["drop_last"] is True
    torch.manual_seed(0)
    agent = nn.Linear(3, 3)

    class Agent(nn.Module):
        def __init__(self):
            super().__init__()
            self.net = agent

        def policy_and_value(self, obs):
            out = self.net(obs)
            return torch.distributions.Categorical(logits=out[:, :2]), out[:, 2]

    model, steps = Agent(), []
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    original = optimizer.step
    optimizer.step = lambda *a, **k: (steps.append(1), original(*a, **k))[1]
    n = 300
    batch = {"obs": torch.randn(n, 3), "actions": torch.randint(0, 2, (n,)), "logprobs": torch.full((n,), -0.7),
             "advantages": torch.randn(n), "returns": torch.randn(n), "values": torch.zeros(n), "next_obs": torch.randn(n, 3)}
    ppo_update(model, optimizer, batch, PPOConfig(ppo_epochs=2, minibatch_size=128, drop_last=True))
    assert len(steps) == 2 * (n // 128)
    steps.clear()
    ppo_update(model, optimizer, batch, PPOConfig(ppo_epochs=2, minibatch_size=128))
    assert len(steps) == 2 * 3  # 128 + 128 + 44
    before = [p.clone() for p in model.parameters()]
    parts = ppo_update(model, optimizer, {k: v[:100] for k, v in batch.items()}, PPOConfig(minibatch_size=128, drop_last=True))
    assert all(np.isnan(v) for v in parts.values())
    assert all(torch.equal(a, b) for a, b in zip(before, model.parameters()))


def test_minibatch_count_gives_n_over_count_transitions_per_step(monkeypatch):
    import cnaplib.ppo

    calls = []
    make = cnaplib.ppo.make_optimizer

    def counting(agent, lr):
        opt = make(agent, lr)
        step = opt.step
        opt.step = lambda *a, **k: (calls.append(1), step(*a, **k))[1]
        return opt

    monkeypatch.setattr(cnaplib.ppo, "make_optimizer", counting)
    config = PPOConfig.dissertation("CartPole-v1", updates_per_rollout=2, ppo_epochs=1, drop_last=True)
    protocol = Protocol(minibatch_count=16)
    agent = build_agent("ppo", "CartPole-v1", CARTPOLE_200, protocol, depth=1, seed=0)
    result = train_as_coded(agent, "CartPole-v1", config, protocol, seed=0, eval_episodes=2, env_kwargs=CARTPOLE_200)
    n = result.total_steps  # one rollout: every step of every env is in the batch
    size = n // 16
    assert len(calls) == 2 * (n // size)


class _AlwaysLeft(nn.Module):
    """A policy that always pushes left (action 0): CartPole episodes of about ten steps."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.zeros(()))

    def policy_and_value(self, obs):
        logits = torch.tensor([[5.0, 0.0]]).expand(len(obs), 2) + self.w
        return torch.distributions.Categorical(logits=logits), torch.zeros(len(obs))


def _running_evaluations_by_hand(seed, n_envs, n_episodes, evaluations):
    """gymnasium's own CartPole-v0 copies, seeded seed + i once, reset unseeded before each
    evaluation; stop at the first vector step where >= n_episodes episodes have ended."""
    envs = [gym.make("CartPole-v0") for _ in range(n_envs)]
    for i, env in enumerate(envs):
        env.reset(seed=seed + i)
    means = []
    for e in range(evaluations):
        if e:
            for env in envs:
                env.reset()
        lengths, running = [], [0] * n_envs
        while len(lengths) < n_episodes:
            for i, env in enumerate(envs):
                _, reward, terminated, truncated, _ = env.step(0)
                running[i] += reward
                if terminated or truncated:
                    lengths.append(running[i])
                    running[i] = 0
                    env.reset()
        means.append(np.mean(lengths))
    return means


def test_running_evaluator_matches_gymnasium_cartpole_v0_by_hand():
    evaluator = RunningEvaluator("CartPole-v1", 15, 123, 100, greedy=True, env_kwargs=CARTPOLE_200)
    got = [evaluator(_AlwaysLeft()) for _ in range(3)]
    assert got == pytest.approx(_running_evaluations_by_hand(123, 15, 100, 3))
    assert len(set(got)) > 1  # not reseeded: every evaluation sees new initial states


def test_build_agent_switches_the_architecture():
    baseline = dataclasses.replace(AS_CODED, aggregation="per-action")  # the baseline has no tree
    agent = build_agent("ppo", "CartPole-v1", CARTPOLE_200, baseline, depth=1, seed=0)
    widths = [(m.in_features, m.out_features) for m in agent.encoder.net if isinstance(m, nn.Linear)]
    assert widths == [(4, 128), (128, 64), (64, 50)]
    assert agent.policy.in_features == 50  # the baseline's heads read z alone ...
    obs, nxt = torch.randn(8, 4), torch.randn(8, 4)
    loss = agent.auxiliary_loss(obs, torch.randint(0, 2, (8,)), nxt)  # ... but it trains TransE
    loss.backward()
    assert torch.isfinite(loss) and agent.transition.state_in.weight.grad.abs().sum() > 0
    acrobot = build_agent("xlvin-r", "Acrobot-v1", {}, AS_CODED, depth=1, seed=0)
    assert [m.out_features for m in acrobot.encoder.net if isinstance(m, nn.Linear)] == [64, 32, 50]
    assert acrobot.executor.graphs == "joint" and acrobot.executor.processor.aggregation == "max"
    ours = build_agent("xlvin-r", "Acrobot-v1", {}, Protocol(), depth=1, seed=0)
    assert ours.executor.processor.aggregation == "sum" and ours.executor.graphs == "per-action"
    with pytest.raises(ValueError, match="joint-max"):
        build_agent("ppo", "CartPole-v1", CARTPOLE_200, Protocol(aggregation="joint-max"), depth=1, seed=0)


def test_joint_max_root_is_the_max_over_children_of_the_processor_messages():
    agent = build_agent("xlvin-r", "CartPole-v1", CARTPOLE_200, Protocol(aggregation="joint-max"), depth=1, seed=0)
    z = torch.randn(5, 50)
    with torch.no_grad():
        x = agent.plan(z)
        ex, proc = agent.executor, agent.executor.processor
        h_root = ex.input_layer(z)
        h_child = ex.input_layer(z[:, None] + agent.transition(z[:, None].expand(5, 2, 50), agent.tree_action_features))
        e = ex.edge_embeddings(agent.tree_action_features)
        messages = proc.message(torch.cat([h_root[:, None].expand(5, 2, -1), h_child, e.expand(5, 2, -1)], -1))
        expected = ex.output_layer(proc.norm(h_root + messages.amax(1)))
    assert torch.allclose(x, expected, atol=1e-5)


def test_next_obs_after_reset_takes_the_following_observation_at_episode_ends():
    from cnaplib.ppo import Rollout

    t, n = 3, 2
    obs = torch.arange(t * n, dtype=torch.float32).view(t, n, 1)
    final = -obs - 1
    terminated = torch.tensor([[False, True], [False, False], [True, False]])
    r = Rollout(obs, torch.zeros(t, n), torch.zeros(t, n), torch.zeros(t, n), torch.zeros(t, n), final,
                torch.zeros(t, n), terminated, torch.zeros(t, n, dtype=torch.bool))
    out = as_coded._next_obs_after_reset(r, np.array([[100.0], [101.0]], np.float32))
    assert out[0, 1, 0] == obs[1, 1, 0] and out[2, 0, 0] == 100.0  # the reset observations
    assert out[0, 0, 0] == final[0, 0, 0] and out[2, 1, 0] == final[2, 1, 0]  # elsewhere unchanged


def test_protocol_rejects_bad_values():
    with pytest.raises(ValueError, match="eval_protocol='x'"):
        Protocol(eval_protocol="x")
    with pytest.raises(ValueError, match="minibatch_count=0"):
        Protocol(minibatch_count=0)
    with pytest.raises(ValueError, match="reset_each_rollout=1"):
        Protocol(reset_each_rollout=1)
    with pytest.raises(ValueError, match="no as-coded encoder width"):
        as_coded.transe_hidden("Pendulum-v1")


def test_experiment_specs():
    from cnaplib.experiments import runs_of

    default = {r.run_id: r.params for r in runs_of("table-4.2.1", "full")}
    ablation = {r.run_id: r.params for r in runs_of("as-coded-ablation", "full")}
    # the ablation's default row is table-4.2.1's CartPole protocol
    assert ablation["ppo-default-seed3"]["ppo"] == default["ppo-CartPole-v1-seed3"]["ppo"]
    assert ablation["ppo-default-seed3"]["protocol"] == Protocol().params()
    coded = {r.run_id: r.params for r in runs_of("table-4.2.1-as-coded", "full")}
    assert len(coded) == 3 * 3 * 5
    for key, value in AS_CODED_PPO.items():
        assert coded["xlvin-r-Acrobot-v1-seed0"]["ppo"][key] == value
    assert coded["xlvin-r-Acrobot-v1-seed0"]["protocol"] == AS_CODED.params()
    assert coded["ppo-CartPole-v1-seed0"]["protocol"]["aggregation"] == "per-action"
    assert ablation["xlvin-r-as-coded-seed0"]["ppo"] == coded["xlvin-r-CartPole-v1-seed0"]["ppo"]
    assert "ppo-max-aggregation-seed0" not in ablation and "xlvin-r-transe-baseline-seed0" not in ablation


def test_linspace_bins_apply_linspace_forces():
    from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv

    from cnaplib.experiments.as_coded import MCC_LINSPACE_ID, register_linspace_env

    register_linspace_env()
    forces = np.linspace(-1, 1, 10)
    for action in (0, 3, 9):
        env, ref = gym.make(MCC_LINSPACE_ID, n_bins=10), Continuous_MountainCarEnv()
        env.reset(seed=5), ref.reset(seed=5)
        for _ in range(20):
            obs, *_ = env.step(action)
            expected, *_ = ref.step(np.array([forces[action]], np.float32))
        assert np.allclose(obs, expected)


def _trained_weights(ppo=None, protocol=None):
    protocol = Protocol(**(protocol or {}))
    config = PPOConfig.dissertation("CartPole-v1", updates_per_rollout=2, **(ppo or {}))
    torch.manual_seed(0)
    agent = build_agent("xlvin-r", "CartPole-v1", CARTPOLE_200, protocol, depth=1, seed=0)
    train_as_coded(agent, "CartPole-v1", config, protocol, seed=0, eval_episodes=2, env_kwargs=CARTPOLE_200)
    return torch.cat([q.detach().flatten() for q in agent.parameters()])


def test_every_training_switch_changes_training_but_max_aggregation_only_rounds():
    base = _trained_weights()
    for ppo, protocol in (({"lr": 1e-3}, None), ({"drop_last": True}, None), ({"gae_lambda": 1.0}, None),
                          ({"clip_value_loss": True, "value_coef": 0.25}, None), (None, {"transe_data": "batch"}),
                          (None, {"minibatch_count": 128})):
        assert (_trained_weights(ppo, protocol) - base).abs().max() > 1e-4, (ppo, protocol)
    # Without LayerNorm (our pretrained executors), max_a (h + m_a) = h + max_a m_a: the code's max over the
    # root's children is our per-action max, to float rounding.
    assert (_trained_weights(None, {"aggregation": "joint-max"}) - base).abs().max() < 1e-5
