"""Our PPO baseline beside Stable-Baselines3's PPO at the same budget (experiment ``ppo-reference``).

A fair check of the baseline needs equal budgets, and SB3 counts rollouts in steps, not
episodes. So both implementations get the same step-counted version of the dissertation's
budget: CartPole one rollout of 24 steps in each of 15 environments (about the 10 episodes of an
untrained policy), then 100 one-epoch updates; Acrobot and MountainCar 20 rollouts of one
episode length (500 and 200 steps) in each of 5 environments, 5 epochs after each. The same
hyperparameters (Table A.5.3), the same network widths, and the same 100 test episodes score both
(our :func:`cnaplib.ppo.evaluate`, greedy). Beside the environments of Table 4.2.1, the check also
runs on chapter 5's MountainCarContinuous with 10 force bins (20 rollouts of 999 steps in 5
environments), where our baseline learns to sit still.

Differences we could not remove: SB3 normalises advantages per minibatch (we do per batch), and
its policy and value networks are separate MLPs (ours share an encoder).

Two more rows answer "is our baseline weak?" (issue 13, section 2):

* ``stable-baselines3-defaults``: SB3's PPO at *its own* default hyperparameters (Adam at 3e-4,
  10 epochs of minibatches of 64, no entropy bonus, its default 64-64 tanh MlpPolicy with separate
  actor and critic) at the same budget: the same environments in the same number, the same total
  steps. Its default rollout of 2048 steps per environment exceeds CartPole's whole budget (24
  steps per environment), so ``n_steps`` is the largest divisor of the budget's steps per
  environment that is at most 2048 (:func:`sb3_default_n_steps`: CartPole 24, Acrobot 2000,
  MountainCar 2000, MountainCarContinuous 1998): the run then ends exactly at the budget, and
  every other setting is SB3's default.
* ``ppo-separate``: our PPO training :class:`cnaplib.agents.SeparatePPO` (SB3's and CleanRL's
  network: separate 64-64 tanh actor and critic) with the hyperparameters of
  :func:`separate_config`, the same as Table 4.2.1's ``ppo-separate`` row uses.
"""

from __future__ import annotations

import time
import warnings

import torch
from torch import nn

from ..envs import DISCRETISED_MCC_ID
from .registry import Experiment, RunSpec
from .table_4_2_1 import seed_run_id
from .table_4_2_1 import COLUMNS as TABLE_4_2_1_COLUMNS
from .table_4_2_1 import EVAL_EPISODES, SEEDS, budget_overrides, env_spaces

IMPLEMENTATIONS = ("cnaplib", "stable-baselines3", "stable-baselines3-defaults", "ppo-separate")
"""the rows of the comparison"""
SB3_DEFAULT_N_STEPS = 2048
"""Stable-Baselines3's default rollout length per environment (``PPO(n_steps=2048)``)"""

MCC_COLUMN = "MountainCarContinuous-v0 (10 bins)"
COLUMNS = {**TABLE_4_2_1_COLUMNS, MCC_COLUMN: (DISCRETISED_MCC_ID, {"n_bins": 10})}
"""Table 4.2.1's environments, and chapter 5's discretised MountainCarContinuous (its PPO baseline)"""

STEPS_PER_ROLLOUT = {"CartPole-v1": 24, "Acrobot-v1": 500, "MountainCar-v0": 200, "CartPole-v1-500": 24, MCC_COLUMN: 999}
"""steps per environment per rollout: the dissertation's episode budget, counted in steps"""


def reference_config(column: str, budget: str = "full"):
    """The step-counted budget both implementations train with on ``column``."""
    from ..ppo import PPOConfig

    env_id = COLUMNS[column][0]
    overrides = {"episodes_per_rollout": None, "steps_per_rollout": STEPS_PER_ROLLOUT[column]}
    if column == MCC_COLUMN and budget == "quick":
        overrides["n_rollouts"] = 2  # as table-4.3's quick budget
    return PPOConfig.dissertation(env_id, **overrides, **budget_overrides(budget, column))


def separate_config(column: str, budget: str = "full"):
    """:func:`reference_config` with ``ppo-separate``'s hyperparameters (see :func:`cnaplib.agents.separate.separate_ppo_config`)."""
    from ..agents.separate import separate_ppo_config

    return separate_ppo_config(reference_config(column, budget))


def sb3_default_n_steps(steps_per_env: int) -> int:
    """The largest divisor of ``steps_per_env`` (the budget's steps per environment) that is at most
    SB3's default 2048: SB3's rollout length, so its run ends exactly at the budget."""
    if not isinstance(steps_per_env, int) or steps_per_env < 1:
        raise ValueError(f"steps_per_env must be an int >= 1, got {steps_per_env!r}")
    return max(d for d in range(1, min(steps_per_env, SB3_DEFAULT_N_STEPS) + 1) if steps_per_env % d == 0)


def sb3_default_settings(config) -> dict:
    """What SB3-at-defaults is given of ``config``: its budget only (environments, total steps)."""
    steps_per_env = config.n_rollouts * config.steps_per_rollout
    return {"n_envs": config.n_envs, "n_steps": sb3_default_n_steps(steps_per_env),
            "total_timesteps": steps_per_env * config.n_envs}


class SB3Agent(nn.Module):
    """A Stable-Baselines3 policy behind our agent interface, so our evaluation scores it."""

    def __init__(self, model):
        super().__init__()
        self.policy = model.policy

    def policy_and_value(self, obs):
        return self.policy.get_distribution(obs).distribution, self.policy.predict_values(obs).squeeze(-1)


def train_sb3(env_id: str, env_kwargs: dict, config, *, seed: int, defaults: dict | None = None):
    """SB3's PPO with ``config``'s hyperparameters and step budget; returns the trained model.

    ``defaults``: :func:`sb3_default_settings` instead: SB3's default hyperparameters at that budget.
    """
    try:
        import gymnasium as gym
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env
    except ImportError as err:  # a benchmark-only dependency
        raise ImportError("the ppo-reference experiment needs stable-baselines3: pip install stable-baselines3==2.9.2") from err

    n_envs = config.n_envs if defaults is None else defaults["n_envs"]
    envs = make_vec_env(lambda: gym.make(env_id, **env_kwargs), n_envs=n_envs, seed=seed)
    with warnings.catch_warnings():  # SB3 warns that 128 does not divide the rollout size: same for us
        warnings.simplefilter("ignore", UserWarning)
        model = _sb3_ppo(PPO, envs, config, seed) if defaults is None else _sb3_ppo_defaults(PPO, envs, defaults["n_steps"], seed)
    total = config.n_rollouts * config.steps_per_rollout * config.n_envs if defaults is None else defaults["total_timesteps"]
    model.learn(total_timesteps=total)
    envs.close()
    return model


def _sb3_ppo(PPO, envs, config, seed):
    from ..devices import current_device

    return PPO(
        "MlpPolicy",
        envs,
        learning_rate=config.lr,
        n_steps=config.steps_per_rollout,
        batch_size=config.minibatch_size,
        n_epochs=config.ppo_epochs * config.updates_per_rollout,  # SB3 reuses a rollout's advantages too
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip,
        ent_coef=config.entropy_coef,
        vf_coef=config.value_coef,
        max_grad_norm=config.max_grad_norm,
        policy_kwargs={"net_arch": [64, 64, 50], "activation_fn": nn.ReLU},  # our Encoder's widths
        seed=seed,
        device=current_device(),
        verbose=0,
    )


def _sb3_ppo_defaults(PPO, envs, n_steps: int, seed: int):
    """SB3's PPO at its defaults but ``n_steps`` (see :func:`sb3_default_n_steps`)."""
    from ..devices import current_device

    return PPO("MlpPolicy", envs, n_steps=n_steps, seed=seed, device=current_device(), verbose=0)


def _runs(budget: str) -> list[RunSpec]:
    runs = []
    for implementation in IMPLEMENTATIONS:
        for column, (env_id, env_kwargs) in COLUMNS.items():
            for seed in SEEDS[budget]:
                config = separate_config(column, budget) if implementation == "ppo-separate" else reference_config(column, budget)
                params = {
                    "implementation": implementation,
                    "column": column,
                    "env_id": env_id,
                    "env_kwargs": env_kwargs,
                    "seed": seed,
                    "eval_episodes": EVAL_EPISODES[budget],
                    "ppo": config.params(),
                }
                if implementation == "stable-baselines3-defaults":
                    params["sb3_defaults"] = sb3_default_settings(config)  # the budget; "ppo" is not used
                runs.append(RunSpec("ppo-reference", seed_run_id(implementation, column, seed), params))
    return runs


def _execute(run: RunSpec) -> dict:
    from ..agents import make_agent
    from ..ppo import PPOConfig, evaluate, run_seeds, torch_threads, train

    p = run.params
    config = PPOConfig(**p["ppo"])
    start = time.perf_counter()
    if p["implementation"] in ("cnaplib", "ppo-separate"):
        obs_dim, nvec = env_spaces(p["env_id"], p["env_kwargs"])
        torch.manual_seed(p["seed"])
        agent = make_agent("ppo" if p["implementation"] == "cnaplib" else "ppo-separate", obs_dim, nvec, seed=p["seed"])
        result = train(agent, p["env_id"], config, seed=p["seed"], eval_episodes=p["eval_episodes"],
                       progress=False, env_kwargs=p["env_kwargs"])
        final, steps = result.final, result.total_steps
    else:
        with torch_threads(1):
            model = train_sb3(p["env_id"], p["env_kwargs"], config, seed=p["seed"], defaults=p.get("sb3_defaults"))
        final = evaluate(SB3Agent(model), p["env_id"], p["eval_episodes"], seed=run_seeds(p["seed"])[2],
                         env_kwargs=p["env_kwargs"])
        steps = int(model.num_timesteps)
    return {"final": float(final), "total_steps": int(steps), "train_seconds": time.perf_counter() - start}


SEARCH_SEEDS = tuple(range(100, 110))
"""the seeds ``ppo-separate``'s hyperparameters were chosen on: not the reported ones (0-4)"""


def search_run(row: str, column: str, overrides: dict | None = None, seeds=SEARCH_SEEDS) -> list[float]:
    """The final-policy means of ``row`` ("ppo-separate", "cnaplib" or "stable-baselines3-defaults")
    on ``column`` at the full budget, one per seed, with ``overrides`` of :func:`reference_config`'s
    hyperparameters: the measurement behind :data:`SEPARATE_SEARCH`. Runs are not stored."""
    import dataclasses

    if row not in IMPLEMENTATIONS:
        raise ValueError(f"row must be one of {IMPLEMENTATIONS}, got {row!r}")
    config = dataclasses.replace(reference_config(column, "full"), **(overrides or {}))
    env_id, env_kwargs = COLUMNS[column]
    finals = []
    for seed in seeds:
        params = {"implementation": row, "column": column, "env_id": env_id, "env_kwargs": env_kwargs, "seed": seed,
                  "eval_episodes": EVAL_EPISODES["full"], "ppo": config.params()}
        if row == "stable-baselines3-defaults":
            params["sb3_defaults"] = sb3_default_settings(config)
        finals.append(_execute(RunSpec("ppo-reference", f"search-{row}-seed{seed}", params))["final"])
    return finals


SEPARATE_SEARCH = (
    # (row, column, overrides of the dissertation's hyperparameters, seeds, mean final-policy reward)
    ("stable-baselines3-defaults", "CartPole-v1", {}, range(100, 110), 71.1),
    ("ppo-separate", "CartPole-v1", {}, range(100, 105), 44.3),
    ("ppo-separate", "CartPole-v1", {"lr": 0.001}, range(100, 105), 43.8),
    ("ppo-separate", "CartPole-v1", {"entropy_coef": 0.0, "minibatch_size": 64}, range(100, 105), 41.5),
    ("ppo-separate", "CartPole-v1", {"entropy_coef": 0.0, "minibatch_size": 64, "updates_per_rollout": 20}, range(100, 105), 52.0),
    ("ppo-separate", "CartPole-v1", {"entropy_coef": 0.0, "minibatch_size": 64, "updates_per_rollout": 10}, range(100, 110), 68.1),
    ("ppo-separate", "CartPole-v1", {"entropy_coef": 0.0, "lr": 0.001, "minibatch_size": 64, "updates_per_rollout": 10}, range(100, 105), 42.2),
    ("ppo-separate", "CartPole-v1", {"minibatch_size": 64, "updates_per_rollout": 10}, range(100, 110), 68.1),
    ("ppo-separate", "CartPole-v1", {"entropy_coef": 0.0, "minibatch_size": 64, "updates_per_rollout": 5}, range(100, 110), 74.0),
    ("ppo-separate", "CartPole-v1", {"entropy_coef": 0.0, "updates_per_rollout": 5}, range(100, 110), 73.4),
    ("ppo-separate", "CartPole-v1", {"updates_per_rollout": 5}, range(100, 110), 73.4),  # chosen: MAX_EPOCHS_PER_ROLLOUT
    ("ppo-separate", "Acrobot-v1", {}, range(100, 105), -87.6),  # already 5 epochs per rollout: unchanged
    ("ppo-separate", "Acrobot-v1", {"entropy_coef": 0.0, "minibatch_size": 64, "ppo_epochs": 10}, range(100, 105), -87.3),  # SB3's optimisation: no better
    ("ppo-separate", "Acrobot-v1", {}, range(100, 110), -131.4),  # one seed of ten at -495.9, the rest -82 to -109
    ("stable-baselines3-defaults", "Acrobot-v1", {}, range(100, 110), -232.5),  # results/benchmarks/ppo_separate_search_acrobot.json
)
"""The search behind ``ppo-separate``'s hyperparameters (:data:`cnaplib.agents.separate.MAX_EPOCHS_PER_ROLLOUT`),
on seeds that are not the reported ones, at the full budget: a record, measured once, of
``numpy.mean(search_run(row, column, overrides, seeds))`` (2026-12-15, about 2-20 s per CartPole run
and 2-8 min per Acrobot run on the course's loaded 2-core machine). The one change kept is the
smallest that makes ppo-separate no weaker than SB3 at its defaults on CartPole: 5 one-epoch updates
on its one rollout instead of 100; entropy bonus and minibatch size made no difference there. On
Acrobot the dissertation's setting already makes 5 passes per rollout and was kept: on the ten search
seeds it is ahead of SB3 at its defaults (-131.4 against -232.5). Whether it does on the reported seeds is for the
``ppo-reference`` report to show (``python -m cnaplib report ppo-reference --budget full``)."""

EXPERIMENT = Experiment(
    "ppo-reference",
    ("ppo-reference",),
    _runs,
    _execute,
    "our PPO baseline and Stable-Baselines3's PPO (ours and its default hyperparameters), and ppo-separate, at the same step-counted budget",
    result_keys=("final", "total_steps"),
)
