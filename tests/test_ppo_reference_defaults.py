"""ppo-reference's rows beyond the dissertation's hyperparameters: SB3 at its defaults and ppo-separate."""

import inspect

import pytest

from cnaplib.experiments import get_experiment
from cnaplib.experiments.ppo_reference import (
    COLUMNS, IMPLEMENTATIONS, SB3_DEFAULT_N_STEPS, reference_config, sb3_default_n_steps, sb3_default_settings,
    separate_config, train_sb3,
)

HYPERPARAMETERS = ("lr", "gamma", "gae_lambda", "clip", "value_coef", "entropy_coef", "aux_coef", "max_grad_norm",
                   "norm_adv", "lr_decay", "minibatch_size", "ppo_epochs", "updates_per_rollout")
"""PPOConfig fields that are hyperparameters, not the budget (environments, rollouts, their length)"""


@pytest.mark.parametrize("steps, expected", [(24, 24), (10_000, 2000), (4000, 2000), (19_980, 1998), (4096, 2048), (2053, 1), (1, 1)])
def test_sb3_default_n_steps_is_the_largest_divisor_up_to_2048(steps, expected):
    n = sb3_default_n_steps(steps)
    # independent check: brute force over every candidate
    assert n == max(d for d in range(1, SB3_DEFAULT_N_STEPS + 1) if steps % d == 0) == expected


@pytest.mark.parametrize("bad", [0, -3, 2.5, "24"])
def test_sb3_default_n_steps_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="steps_per_env"):
        sb3_default_n_steps(bad)


@pytest.mark.parametrize("column", list(COLUMNS))
def test_sb3_defaults_get_the_same_total_steps(column):
    config = reference_config(column)
    settings = sb3_default_settings(config)
    assert settings["total_timesteps"] == config.n_rollouts * config.steps_per_rollout * config.n_envs
    assert settings["total_timesteps"] % (settings["n_steps"] * settings["n_envs"]) == 0  # whole SB3 rollouts


def test_runs_hold_every_row_and_keep_the_old_ones():
    runs = get_experiment("ppo-reference").runs("full")
    ids = [r.run_id for r in runs]
    assert len(ids) == len(set(ids)) == len(IMPLEMENTATIONS) * len(COLUMNS) * 5
    for r in runs:
        p, column = r.params, r.params["column"]
        if p["implementation"] in ("cnaplib", "stable-baselines3"):
            assert "sb3_defaults" not in p and p["ppo"] == reference_config(column).params()
        elif p["implementation"] == "stable-baselines3-defaults":
            assert p["sb3_defaults"] == sb3_default_settings(reference_config(column))
        else:
            assert p["ppo"] == separate_config(column).params()


def test_ppo_separate_has_the_same_hyperparameters_in_table_4_2_1():
    reference = {r.params["column"]: r.params["ppo"] for r in get_experiment("ppo-reference").runs("full")
                 if r.params["implementation"] == "ppo-separate"}
    table = {r.params["column"]: r.params["ppo"] for r in get_experiment("table-4.2.1").runs("full")
             if r.params["agent"] == "ppo-separate"}
    assert set(table) <= set(reference)
    for column, p in table.items():
        assert {k: p[k] for k in HYPERPARAMETERS} == {k: reference[column][k] for k in HYPERPARAMETERS}, column


def test_sb3_defaults_run_is_sb3s_defaults_at_our_budget():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    config = reference_config("CartPole-v1", "quick")
    env_id, env_kwargs = COLUMNS["CartPole-v1"]
    settings = sb3_default_settings(config)
    model = train_sb3(env_id, env_kwargs, config, seed=0, defaults=settings)
    assert model.num_timesteps == settings["total_timesteps"] == 15 * 24
    assert model.n_steps == 24 and model.n_envs == 15
    defaults = {k: v.default for k, v in inspect.signature(PPO.__init__).parameters.items()}
    for name in ("batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm"):
        assert getattr(model, name) == defaults[name], name
    assert model.learning_rate == defaults["learning_rate"]
    assert model.policy.net_arch == {"pi": [64, 64], "vf": [64, 64]}  # SB3's default network


def test_search_run_rejects_an_unknown_row():
    from cnaplib.experiments.ppo_reference import search_run

    with pytest.raises(ValueError, match="row"):
        search_run("ppo-wider", "CartPole-v1", seeds=(100,))


def test_the_search_record_names_the_hyperparameters_in_use():
    import dataclasses

    from cnaplib.experiments.ppo_reference import SEARCH_SEEDS, SEPARATE_SEARCH

    for row, column, overrides, seeds, _ in SEPARATE_SEARCH:
        assert not set(seeds) & {0, 1, 2, 3, 4} and set(seeds) <= set(SEARCH_SEEDS)  # never the reported seeds
    chosen = {(c, tuple(sorted(o.items()))) for r, c, o, _, _ in SEPARATE_SEARCH if r == "ppo-separate"}
    for column in ("CartPole-v1", "Acrobot-v1"):
        in_use = separate_config(column)
        assert any(c == column and dataclasses.replace(reference_config(column), **dict(o)) == in_use for c, o in chosen), column
