"""PPO (cnaplib.ppo) and the classic-control environments (cnaplib.envs), on hand-made answers."""

import math

import gymnasium as gym
from gymnasium.vector import AutoresetMode
import numpy as np
import pytest
import torch
from torch import nn
from torch.distributions import Categorical, Independent

from batched_check import assert_batched_matches_gymnasium
from cnaplib.envs import DISCRETISED_MCC_ID, DISSERTATION_ENV_KWARGS, make_env, make_vector_env, max_episode_steps
from cnaplib.ppo import (
    EpisodeLog,
    PPOConfig,
    collect_rollout,
    compute_gae,
    evaluate,
    evaluate_episodes,
    ppo_loss,
    run_seeds,
    train,
)


class MLPAgent(nn.Module):
    """The smallest agent of the interface: separate tanh MLPs for the policy and the value."""

    def __init__(self, obs_dim=4, n_actions=2, hidden=64):
        super().__init__()
        self.actor = nn.Sequential(nn.Linear(obs_dim, hidden), nn.Tanh(),
                                   nn.Linear(hidden, n_actions))
        self.critic = nn.Sequential(nn.Linear(obs_dim, hidden), nn.Tanh(), nn.Linear(hidden, 1))

    def policy_and_value(self, obs):
        return Categorical(logits=self.actor(obs)), self.critic(obs).squeeze(-1)


class ConstantAgent(MLPAgent):
    """Always the same action greedily (a large logit), for tests of the environments."""

    def __init__(self, action=0, n_actions=2, obs_dim=4):
        super().__init__(obs_dim, n_actions)
        self.logits = torch.full((n_actions,), -10.0)
        self.logits[action] = 10.0

    def policy_and_value(self, obs):
        return Categorical(logits=self.logits.expand(len(obs), -1)), self.critic(obs).squeeze(-1)


# ---------------------------------------------------------------------------------- GAE


def test_gae_against_hand_computed_values():
    # gamma = 0.9, lambda = 0.8, gamma * lambda = 0.72. Five steps of one environment:
    # t=0 ordinary; t=1 terminated (its next value 9.0 must be ignored); t=2 ordinary (a new
    # episode); t=3 truncated (bootstrap from V(final obs) = 0.6, but no recursion past it);
    # t=4 ordinary, cut by the rollout's end (bootstrap from V(next obs) = 0.7).
    rewards = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0])
    values = torch.tensor([0.5, 0.4, 0.3, 0.2, 0.1])
    next_values = torch.tensor([0.4, 9.0, 0.2, 0.6, 0.7])
    terminated = torch.tensor([False, True, False, False, False])
    truncated = torch.tensor([False, False, False, True, False])
    # deltas: 1 + .9*.4 - .5 = 0.86;  2 - .4 = 1.6;  3 + .9*.2 - .3 = 2.88;
    #         4 + .9*.6 - .2 = 4.34;  5 + .9*.7 - .1 = 5.53
    # A_4 = 5.53; A_3 = 4.34 (truncated); A_2 = 2.88 + .72 * 4.34 = 6.0048;
    # A_1 = 1.6 (terminated); A_0 = 0.86 + .72 * 1.6 = 2.012
    expected_adv = torch.tensor([2.012, 1.6, 6.0048, 4.34, 5.53])
    expected_ret = torch.tensor([2.512, 2.0, 6.3048, 4.54, 5.63])
    adv, ret = compute_gae(rewards, values, next_values, terminated, truncated, 0.9, 0.8)
    torch.testing.assert_close(adv, expected_adv)
    torch.testing.assert_close(ret, expected_ret)

    # (T, N): environments are independent columns
    stack = lambda x: torch.stack([x, x.flip(0)], dim=1)  # noqa: E731
    adv2, _ = compute_gae(stack(rewards), stack(values), stack(next_values), stack(terminated),
                          stack(truncated), 0.9, 0.8)
    torch.testing.assert_close(adv2[:, 0], expected_adv)
    alone, _ = compute_gae(rewards.flip(0), values.flip(0), next_values.flip(0),
                           terminated.flip(0), truncated.flip(0), 0.9, 0.8)
    torch.testing.assert_close(adv2[:, 1], alone)


def test_rollout_stores_final_observations_and_their_values():
    torch.manual_seed(0)
    agent = MLPAgent()
    envs = make_vector_env("CartPole-v1", 3, max_episode_steps=5)  # truncations every 5 steps
    obs, _ = envs.reset(seed=0)
    rollout, last_obs = collect_rollout(agent, envs, obs, EpisodeLog(3), steps=12)
    done = rollout.terminated | rollout.truncated
    assert rollout.truncated[4].all() and rollout.truncated[9].all()  # the 5-step time limit
    for t in range(11):
        same = (rollout.next_obs[t] == rollout.obs[t + 1]).all(-1)
        assert torch.equal(same, ~done[t])  # at an episode's end next_obs is the final obs
    assert torch.equal(rollout.next_obs[-1], torch.as_tensor(last_obs))
    with torch.no_grad():
        _, v = agent.policy_and_value(rollout.next_obs.flatten(0, 1))
    torch.testing.assert_close(rollout.next_values.flatten(), v)


# ---------------------------------------------------------------------------------- the loss


def test_clipped_loss_against_hand_computed_values():
    # epsilon = 0.2: ratios inside [0.8, 1.2] and outside it, positive and negative advantages
    ratio = torch.tensor([0.5, 0.5, 1.1, 1.5, 1.5, 1.0])
    adv = torch.tensor([2.0, -2.0, 2.0, 2.0, -2.0, -0.5])
    # min(r A, clip(r) A):  min(1.0, 1.6) = 1.0;  min(-1.0, -1.6) = -1.6;  min(2.2, 2.2) = 2.2;
    #                       min(3.0, 2.4) = 2.4;  min(-3.0, -2.4) = -3.0;  -0.5
    # mean = 0.5 / 6, so the policy loss is -1/12
    old = torch.log(torch.tensor([0.2, 0.3, 0.4, 0.1, 0.25, 0.5]))
    new = (old + ratio.log()).requires_grad_()
    values = torch.tensor([1.0, 2.0, 3.0, 0.0, 0.0, 0.0])
    returns = torch.tensor([0.0, 2.0, 5.0, 0.0, 1.0, 0.0])  # squared errors 1, 0, 4, 0, 1, 0
    entropy = torch.full((6,), 0.6)
    total, parts = ppo_loss(new, old, adv, values, returns, entropy, clip=0.2, value_coef=0.5,
                            entropy_coef=0.01)
    assert parts["policy"] == pytest.approx(-1 / 12)
    assert parts["value"] == pytest.approx(1.0)
    assert parts["entropy"] == pytest.approx(0.6)
    assert parts["clip_fraction"] == pytest.approx(4 / 6)
    assert total.item() == pytest.approx(-1 / 12 + 0.5 * 1.0 - 0.01 * 0.6)
    # where the clipped term is the minimum the gradient vanishes; elsewhere d/dlogp = -r A / 6
    total.backward()
    expected = torch.tensor([-0.5 * 2.0, 0.0, -1.1 * 2.0, 0.0, 1.5 * 2.0, 0.5]) / 6
    torch.testing.assert_close(new.grad, expected)


# ---------------------------------------------------------------------------------- configuration


@pytest.mark.parametrize(
    "field, value",
    [("lr", 0.0), ("gamma", 1.5), ("gae_lambda", -0.1), ("clip", 0.0), ("entropy_coef", -1.0),
     ("max_grad_norm", 0.0), ("n_envs", 0), ("ppo_epochs", 2.5), ("minibatch_size", True),
     ("episodes_per_rollout", 0), ("steps_per_rollout", 64)],
)
def test_bad_config_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"PPOConfig\.{field}="):
        PPOConfig(**{field: value})


def test_defaults_are_table_a53_and_dissertation_budgets():
    c = PPOConfig()
    assert (c.lr, c.gamma, c.gae_lambda, c.clip) == (3e-4, 0.99, 0.95, 0.2)
    assert (c.value_coef, c.entropy_coef, c.aux_coef, c.max_grad_norm) == (0.5, 0.01, 0.001, 0.5)
    assert (c.ppo_epochs, c.minibatch_size, c.lr_decay) == (5, 128, False)
    cp = PPOConfig.dissertation("CartPole-v1")
    assert (cp.n_rollouts, cp.episodes_per_rollout, cp.n_envs, cp.updates_per_rollout,
            cp.ppo_epochs) == (1, 10, 15, 100, 1)
    mc = PPOConfig.dissertation("MountainCar-v0", lr=1e-3)
    assert (mc.n_rollouts, mc.episodes_per_rollout, mc.n_envs, mc.lr) == (20, 5, 5, 1e-3)


# ---------------------------------------------------------------------------------- budgets


@pytest.mark.parametrize("episodes, n_envs", [(10, 15), (5, 5), (7, 2)])
def test_episode_budget_stops_right_after_the_kth_episode(episodes, n_envs):
    torch.manual_seed(0)
    envs = make_vector_env("CartPole-v1", n_envs, max_episode_steps=200)
    obs, _ = envs.reset(seed=1)
    log = EpisodeLog(n_envs)
    rollout, _ = collect_rollout(MLPAgent(), envs, obs, log, episodes=episodes)
    ends = (rollout.terminated | rollout.truncated).sum(1)  # episodes finished at each step
    assert ends.sum() >= episodes > ends[:-1].sum()
    assert len(log.returns) == ends.sum() == len(log.end_steps)
    assert log.steps == len(rollout) * n_envs
    # the unfinished episodes stay in the batch and are bootstrapped at the cut
    assert rollout.obs.shape == (len(rollout), n_envs, 4)


def test_step_budget_and_episodes_carry_over_between_rollouts():
    torch.manual_seed(0)
    config = PPOConfig(n_envs=4, n_rollouts=3, episodes_per_rollout=None, steps_per_rollout=50,
                       ppo_epochs=1)
    result = train(MLPAgent(), "CartPole-v1", config, seed=0, progress=False, eval_episodes=5)
    assert result.total_steps == 3 * 50 * 4
    assert len(result.losses) == 3 and not result.eval_means and result.best is None
    lengths = np.array(result.episode_lengths)
    assert lengths.sum() <= result.total_steps and (lengths >= 8).all()
    assert np.all(np.diff(result.episode_end_steps) >= 0)


# ---------------------------------------------------------------------------------- training


def test_training_is_deterministic_given_the_seed():
    config = PPOConfig(n_envs=3, n_rollouts=2, episodes_per_rollout=6, ppo_epochs=2,
                       minibatch_size=32, lr_decay=True)

    def run(seed):
        torch.manual_seed(seed)
        agent = MLPAgent()
        result = train(agent, "CartPole-v1", config, seed=seed, progress=False,
                       eval_every_update=True, eval_episodes=10,
                       env_kwargs={"max_episode_steps": 200})
        return result, agent.state_dict()

    (a, wa), (b, wb), (c, _) = run(3), run(3), run(4)
    assert a.episode_returns == b.episode_returns and a.losses == b.losses
    assert a.eval_means == b.eval_means and a.final == b.final
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k
    assert a.episode_returns != c.episode_returns


@pytest.mark.parametrize("seed", [0, 1])
def test_ppo_learns_cartpole(seed):
    # 32 rollouts of 8 envs x 128 steps (33k steps, ~3 s); random play scores ~22. Seeds 0-7
    # all reach a greedy test mean >= 170 of 200 with this budget.
    config = PPOConfig(n_envs=8, n_rollouts=32, episodes_per_rollout=None, steps_per_rollout=128,
                       ppo_epochs=4, minibatch_size=256)
    torch.manual_seed(seed)
    result = train(MLPAgent(), "CartPole-v1", config, seed=seed, progress=False,
                   env_kwargs=DISSERTATION_ENV_KWARGS["CartPole-v1"])
    assert result.final > 150


class RecordingAgent(MLPAgent):
    """Records what the optional hooks receive; its auxiliary loss pulls a dummy weight to 0."""

    def __init__(self):
        super().__init__()
        self.dummy = nn.Parameter(torch.ones(()))
        self.calls, self.rollouts = [], []

    def auxiliary_loss(self, obs, actions, next_obs):
        self.calls.append((obs.shape, actions.shape, next_obs.shape))
        return self.dummy**2

    def on_rollout(self, obs, actions, next_obs):
        self.rollouts.append((obs.clone(), actions.clone(), next_obs.clone()))


def test_auxiliary_loss_and_rollout_hooks():
    torch.manual_seed(0)
    agent = RecordingAgent()
    config = PPOConfig(n_envs=2, n_rollouts=1, episodes_per_rollout=None, steps_per_rollout=30,
                       ppo_epochs=2, minibatch_size=25, aux_coef=1.0, max_grad_norm=1e9)
    result = train(agent, "CartPole-v1", config, seed=0, progress=False, eval_episodes=2)
    assert [c[1] for c in agent.calls] == [(25,), (25,), (10,)] * 2  # 60 = 25 + 25 + 10
    assert all(c[0] == c[2] == (c[1][0], 4) for c in agent.calls)
    obs, actions, next_obs = agent.rollouts[0]
    assert obs.shape == next_obs.shape == (60, 4) and actions.shape == (60,)
    assert agent.dummy.item() < 1.0 and "auxiliary" in result.losses[0]


class MultiDiscreteCartPole(gym.ActionWrapper):
    """CartPole with MultiDiscrete([2, 2]) actions, of which only the first one acts."""

    def __init__(self, env):
        super().__init__(env)
        self.action_space = gym.spaces.MultiDiscrete([2, 2])

    def action(self, action):
        return int(action[0])


class FactorisedAgent(MLPAgent):
    def __init__(self):
        super().__init__(4, 4)

    def policy_and_value(self, obs):
        logits = self.actor(obs).view(-1, 2, 2)  # (B, D = 2, K = 2)
        return Independent(Categorical(logits=logits), 1), self.critic(obs).squeeze(-1)


def test_multidiscrete_actions_are_kept_generic():
    if "TestMultiDiscreteCartPole-v0" not in gym.registry:
        gym.register("TestMultiDiscreteCartPole-v0", max_episode_steps=200,
                     entry_point=lambda: MultiDiscreteCartPole(gym.make("CartPole-v1").unwrapped))
    torch.manual_seed(0)
    config = PPOConfig(n_envs=3, n_rollouts=2, episodes_per_rollout=4, ppo_epochs=1)
    agent = FactorisedAgent()
    result = train(agent, "TestMultiDiscreteCartPole-v0", config, seed=0, progress=False,
                   eval_every_update=True, eval_episodes=4)
    assert len(result.eval_means) == 2 and len(result.episode_returns) >= 8


# ---------------------------------------------------------------------------------- evaluation


@pytest.mark.parametrize("batched_env", [True, False])
def test_evaluation_honours_the_time_limit(batched_env):
    # always pushing one way fells the pole after 8-10 steps: a 5-step limit cuts every episode
    agent = ConstantAgent(0)
    kw = {"max_episode_steps": 5}
    returns = evaluate_episodes(agent, "CartPole-v1", 20, seed=0, env_kwargs=kw,
                                batched_env=batched_env)
    assert (returns == 5).all()
    returns = evaluate_episodes(agent, "CartPole-v1", 20, seed=0, batched_env=batched_env)
    assert ((8 <= returns) & (returns <= 11)).all()


def test_evaluation_is_seeded_and_leaves_global_rng_alone():
    torch.manual_seed(0)
    agent = MLPAgent(6, 3)
    torch.manual_seed(123)
    expected_next = torch.rand(1)
    torch.manual_seed(123)
    a = evaluate(agent, "Acrobot-v1", 3, seed=5, greedy=False, env_kwargs={"max_episode_steps": 40})
    assert torch.equal(torch.rand(1), expected_next)
    b = evaluate(agent, "Acrobot-v1", 3, seed=5, greedy=False, env_kwargs={"max_episode_steps": 40})
    assert a == b == -40.0
    assert evaluate(MLPAgent(2, 3), "MountainCar-v0", 4, seed=5) == -200.0


def test_training_and_test_seeds_never_overlap():
    blocks = [run_seeds(s) for s in range(50)]
    starts = sorted(x for b in blocks for x in b)
    assert np.all(np.diff(starts) >= 10**6)  # each block has room for 10^6 environments
    with pytest.raises(ValueError, match="seed=-1"):
        run_seeds(-1)


# ---------------------------------------------------------------------------------- environments


def test_environment_construction():
    env = make_env("CartPole-v1", **DISSERTATION_ENV_KWARGS["CartPole-v1"])
    assert env.spec.max_episode_steps == 200
    assert make_env("CartPole-v1").spec.max_episode_steps == 500
    assert max_episode_steps(make_vector_env("CartPole-v1", 2, max_episode_steps=200)) == 200
    batched = make_vector_env("CartPole-v1", 2, vectorization_mode="vector_entry_point",
                              autoreset_mode=None, max_episode_steps=200)
    assert max_episode_steps(batched) == 200
    assert max_episode_steps(make_vector_env("Acrobot-v1", 1)) == 500
    assert max_episode_steps(make_vector_env("MountainCar-v0", 1)) == 200
    with pytest.raises(ValueError, match="env_id='CartPole-v9'"):
        make_env("CartPole-v9")
    for bad in (0, 2.0, None):
        with pytest.raises(ValueError, match=f"n_envs={bad!r}"):
            make_vector_env("CartPole-v1", bad)
    with pytest.raises(ValueError, match="vector_entry_point"):
        make_vector_env("Pendulum-v1", 2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="autoreset_mode"):
        make_vector_env("Acrobot-v1", 2, vectorization_mode="vector_entry_point", autoreset_mode="sometimes")
    assert math.isfinite(evaluate(MLPAgent(), "CartPole-v1", 3, seed=0))


HEURISTICS = {  # simple policies that finish episodes early, so that autoresets get tested
    "CartPole-v1": lambda obs: (obs[:, 2] > 0).astype(np.int64),  # push towards the lean: balances a while
    "Acrobot-v1": lambda obs: np.where(obs[:, 5] > 0, 2, 0),  # push with the lower joint's spin
    "MountainCar-v0": lambda obs: np.where(obs[:, 1] >= 0, 2, 0),  # push along the velocity
}


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1", "MountainCar-v0"])
def test_batched_env_equals_gymnasium_step_by_step(env_id):
    n, rng = 8, np.random.default_rng(0)
    batched = make_vector_env(env_id, n, vectorization_mode="vector_entry_point",
                              autoreset_mode=None)
    envs = [make_env(env_id) for _ in range(n)]
    episodes, _ = assert_batched_matches_gymnasium(batched, envs, HEURISTICS[env_id], seed=11, steps=300,
                                                   rng=rng, n_actions=envs[0].action_space.n, explore=0.2)
    assert episodes >= n  # the comparison covered goals reached and autoresets


@pytest.mark.parametrize("env_id, kwargs", [("CartPole-v1", {"max_episode_steps": 30}), ("Acrobot-v1", {"max_episode_steps": 80}),
                                             ("MountainCar-v0", {}), (DISCRETISED_MCC_ID, {})])
def test_batched_same_step_autoreset_equals_sync_vector_env(env_id, kwargs):
    """Training rollouts use the batched envs in SAME_STEP mode: every output, final_obs included,
    must be what gymnasium's SyncVectorEnv of plain copies gives, bit for bit."""
    n, rng = 6, np.random.default_rng(1)
    batched = make_vector_env(env_id, n, vectorization_mode="vector_entry_point", **kwargs)
    sync = make_vector_env(env_id, n, **kwargs)
    assert batched.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, _ = batched.reset(seed=5)
    assert np.array_equal(obs, sync.reset(seed=5)[0])
    policy = HEURISTICS.get(env_id, lambda obs: np.zeros(len(obs), dtype=np.int64))
    ended = {"terminated": 0, "truncated": 0}
    for _ in range(1500):
        explore = rng.random(n) < 0.3
        actions = np.where(explore, rng.integers(0, batched.single_action_space.n, n), policy(obs))
        out, expected = batched.step(actions), sync.step(actions)
        for got, want in zip(out[:4], expected[:4]):
            assert np.array_equal(got, want)
        obs = out[0]
        done = out[2] | out[3]
        if done.any():
            assert np.array_equal(np.stack(out[4]["final_obs"][done]), np.stack(expected[4]["final_obs"][done]))
            assert np.array_equal(out[4]["_final_obs"], done)
        ended["terminated"] += int(out[2].sum())
        ended["truncated"] += int(out[3].sum())
    assert ended["truncated"] > 0 and (env_id == DISCRETISED_MCC_ID or ended["terminated"] > 0)


class HeuristicAgent(MLPAgent):
    """Greedily the HEURISTICS policy of an environment (below), which reaches the goal."""

    def __init__(self, env_id):
        super().__init__(*{"Acrobot-v1": (6, 3), "MountainCar-v0": (2, 3)}[env_id])
        self.env_id = env_id

    def policy_and_value(self, obs):
        action = torch.as_tensor(HEURISTICS[self.env_id](obs.numpy()))
        logits = 10.0 * nn.functional.one_hot(action, 3).float()
        return Categorical(logits=logits), self.critic(obs).squeeze(-1)


@pytest.mark.parametrize("env_id", ["Acrobot-v1", "MountainCar-v0"])
def test_batched_and_plain_evaluation_agree(env_id):
    agent = HeuristicAgent(env_id)
    a = evaluate_episodes(agent, env_id, 8, seed=3, batched_env=True)
    b = evaluate_episodes(agent, env_id, 8, seed=3, batched_env=False)
    np.testing.assert_array_equal(a, b)
    assert len(set(a)) > 1 and a.max() > -200  # episodes of different lengths, goals reached
