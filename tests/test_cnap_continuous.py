"""CNAP on continuous actions (section 4.3): the discretised MountainCarContinuous, agents on
MultiDiscrete actions, and the declaration of the table-4.3 experiment."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from batched_check import assert_batched_matches_gymnasium
from cnaplib import experiments, report
from cnaplib.experiments import table_4_3
from cnaplib.agents import MAX_TREE_WIDTH, XLVIN, action_nvec, make_agent
from cnaplib.envs import (
    DISCRETISED_MCC_ID,
    DiscretisedMountainCarContinuousVectorEnv,
    bin_centres,
    make_env,
    make_vector_env,
)
from cnaplib.paper import PAPER
from cnaplib.ppo import evaluate_episodes

# ---------------------------------------------------------------------------------- environment


def push_with_velocity(obs, n_bins):
    """Full force along the velocity: reaches the flag in about 100-150 steps."""
    return np.where(obs[:, 1] >= 0, n_bins - 1, 0)


@pytest.mark.parametrize("n_bins", [5, 10])
def test_batched_env_equals_gymnasium_step_by_step(n_bins):
    n, rng, limit = 6, np.random.default_rng(0), 120  # a short limit: timeouts and goals both occur
    batched = make_vector_env(DISCRETISED_MCC_ID, n, vectorization_mode="vector_entry_point",
                              autoreset_mode=None, n_bins=n_bins, max_episode_steps=limit)
    envs = [make_env(DISCRETISED_MCC_ID, n_bins=n_bins, max_episode_steps=limit) for _ in range(n)]
    goals, timeouts = assert_batched_matches_gymnasium(batched, envs, lambda obs: push_with_velocity(obs, n_bins),
                                                       seed=5, steps=700, rng=rng, n_actions=n_bins, explore=0.3)
    assert goals >= 3 and timeouts >= 1


def test_registered_env_passes_the_checker_and_bins_its_force():
    env = gym.make(DISCRETISED_MCC_ID, n_bins=7)
    assert env.action_space == spaces.Discrete(7) and env.spec.max_episode_steps == 999
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker prefers unwrapped envs; the wrapper is the point
        check_env(env, skip_render_check=True)
    env.reset(seed=0)
    for i, force in enumerate(bin_centres(-1.0, 1.0, 7)[0]):
        env.reset(seed=0)
        _, reward, terminated, _, _ = env.step(i)
        assert not terminated
        assert reward == pytest.approx(-0.1 * force**2, rel=1e-6)  # the action cost 0.1 a^2
    vector = gym.make_vec(DISCRETISED_MCC_ID, 3, vectorization_mode="vector_entry_point", n_bins=7)
    assert isinstance(vector, DiscretisedMountainCarContinuousVectorEnv)
    assert vector.single_action_space == spaces.Discrete(7) and vector.max_episode_steps == 999


@pytest.mark.parametrize("n_bins", [1, 2.5, True])
def test_bad_bin_counts_are_refused(n_bins):
    with pytest.raises(ValueError, match="n_bins must be an integer >= 2"):
        DiscretisedMountainCarContinuousVectorEnv(2, n_bins=n_bins)
    with pytest.raises(ValueError, match="n_bins must be an integer >= 2"):
        make_env(DISCRETISED_MCC_ID, n_bins=n_bins)


@pytest.mark.parametrize("greedy", [True, False])
def test_batched_and_plain_evaluation_agree(greedy):
    agent = make_agent("xlvin-r", 2, 5, seed=0)
    kw = {"n_bins": 5, "max_episode_steps": 150}
    a = evaluate_episodes(agent, DISCRETISED_MCC_ID, 6, seed=2, greedy=greedy, env_kwargs=kw, batched_env=True)
    b = evaluate_episodes(agent, DISCRETISED_MCC_ID, 6, seed=2, greedy=greedy, env_kwargs=kw, batched_env=False)
    np.testing.assert_array_equal(a, b)
    # An untrained agent never reaches the flag: it pays for its force (0 if it always picks the
    # middle of 5 bins, force 0, as the greedy one may).
    assert (a <= 0).all() and (greedy or (a < 0).all())


# ---------------------------------------------------------------------------------- agents


@pytest.mark.parametrize("name", ["ppo", "xlvin-r", "xlvin-b"])
def test_agents_act_on_multidiscrete_actions(name):
    nvec = (3, 3)
    agent = make_agent(name, 4, nvec, depth=2, seed=0)
    dist, value = agent.policy_and_value(torch.randn(7, 4))
    actions = dist.sample()
    assert actions.shape == (7, 2) and ((actions >= 0) & (actions < 3)).all()
    assert dist.log_prob(actions).shape == (7,) and dist.entropy().shape == (7,) and value.shape == (7,)
    assert agent.policy.out_features == 6  # N * D logits, not N ** D
    if name != "ppo":
        assert isinstance(agent, XLVIN) and agent.width == 9  # every joint action expanded
        assert agent.tree_action_features.shape == (9, 6)  # one-hot per dimension, concatenated
        aux = agent.auxiliary_loss(torch.randn(7, 4), actions, torch.randn(7, 4))
        assert aux.shape == () and aux.requires_grad


def test_one_dimension_is_the_discrete_agent():
    a, b = make_agent("xlvin-r", 4, 5, seed=1), make_agent("xlvin-r", 4, [5], seed=1)
    for key, value in a.state_dict().items():
        torch.testing.assert_close(value, b.state_dict()[key], rtol=0, atol=0)


def test_action_nvec_and_its_errors():
    assert action_nvec(3) == (3,) and action_nvec([4, 2]) == (4, 2)
    assert action_nvec(spaces.Discrete(6)) == (6,) and action_nvec(spaces.MultiDiscrete([5, 5, 5])) == (5, 5, 5)
    for bad in (0, [3, 0], "ab", 2.5, spaces.Box(-1, 1, (2,))):
        with pytest.raises(ValueError, match="n_actions|nvec"):
            action_nvec(bad)
    with pytest.raises(ValueError, match=f"MAX_TREE_WIDTH={MAX_TREE_WIDTH}"):
        make_agent("xlvin-r", 4, [10] * 4)  # 10,000 joint actions at every node
    assert make_agent("xlvin-r", 4, [10] * 4, tree_actions=torch.zeros(3, 4, dtype=torch.long)).width == 3


# ---------------------------------------------------------------------------------- experiment


def test_every_table_cell_has_its_runs_declared():
    for budget in ("quick", "full"):
        declared = {r.run_id: r for r in experiments.runs_of("table-4.3", budget)}
        for name in ("table-4.3.1", "table-4.3.2", "table-4.3.3"):
            spec = report.get_table(name)
            for row in spec.rows:
                for column in spec.columns:
                    ids = spec.cell_runs(row, column, budget)
                    assert len(ids) == len(table_4_3.SEEDS[budget])
                    depth = declared[ids[0]].params["depth"] if ids[0] in declared else 3
                    assert set(ids) <= set(declared) or (budget == "quick" and depth > table_4_3.QUICK_MAX_DEPTH)
    full = experiments.runs_of("table-4.3", "full")
    # 9 (agent, bins) at one step + 4 (CNAP, 2 or 3 steps) at 10 bins, and our added rows:
    # ppo-separate at the 3 bin counts, cnap-r-separate at 10 bins (Table 4.3.1's setting)
    assert len(full) == (13 + 3 + 1) * 5
    p = {r.run_id: r.params for r in full}["cnap-b-bins15-depth1-seed3"]
    assert p["env_kwargs"] == {"n_bins": 15} and p["executor"] == "binary-tree" and not p["eval_greedy"]
    assert p["ppo"]["n_rollouts"] == 20 and p["ppo"]["episodes_per_rollout"] == 5 and p["ppo"]["n_envs"] == 5
    # Table 4.3.1 is the shared 10-bin, one-step cell of the other two.
    shared = report.get_table("table-4.3.1").cell_runs("cnap-r", "MountainCarContinuous-v0", "full")
    assert shared == report.get_table("table-4.3.2").cell_runs("cnap-r", "10 bins", "full")
    assert shared == report.get_table("table-4.3.3").cell_runs("cnap-r", "1 step", "full")
    assert PAPER["table-4.3.2"][("cnap-r", "10 bins", "best-during-training")] == PAPER["table-4.3.1"][("cnap-r", "MountainCarContinuous-v0", "best-during-training")]


def test_a_run_records_both_protocols(tmp_path, monkeypatch):
    monkeypatch.setattr(table_4_3, "QUICK_ROLLOUTS", 1)
    monkeypatch.setitem(table_4_3.EVAL_EPISODES, "quick", 3)
    summary = experiments.reproduce("table-4.3", "quick", tmp_path, progress=False, run_ids=["ppo-bins5-depth1-seed0"])
    assert summary.executed == ["ppo-bins5-depth1-seed0"]
    result = experiments.load_results("table-4.3", "quick", tmp_path)["ppo-bins5-depth1-seed0"]
    train = result["train"]
    assert len(train["eval_means"]) == 1 and result["best-during-training"] == max(train["eval_means"])
    assert len(train["episode_returns"]) >= 5 and result["training_goals"] == sum(r > 0 for r in train["episode_returns"])
    df = report.table("table-4.3.2", "quick", tmp_path).set_index(["row", "column", "metric"])
    assert df.loc[("ppo", "5 bins", "final"), "ours_mean"] == result["final"]
    assert df.loc[("ppo", "5 bins", "final"), "n"] == 1 and df.loc[("ppo", "10 bins", "final"), "n"] == 0
