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

IMPLEMENTATIONS = ("cnaplib", "stable-baselines3")
"""the rows of the comparison"""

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


class SB3Agent(nn.Module):
    """A Stable-Baselines3 policy behind our agent interface, so our evaluation scores it."""

    def __init__(self, model):
        super().__init__()
        self.policy = model.policy

    def policy_and_value(self, obs):
        return self.policy.get_distribution(obs).distribution, self.policy.predict_values(obs).squeeze(-1)


def train_sb3(env_id: str, env_kwargs: dict, config, *, seed: int):
    """SB3's PPO with ``config``'s hyperparameters and step budget; returns the trained model."""
    try:
        import gymnasium as gym
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env
    except ImportError as err:  # a benchmark-only dependency
        raise ImportError("the ppo-reference experiment needs stable-baselines3: pip install stable-baselines3==2.9.2") from err

    envs = make_vec_env(lambda: gym.make(env_id, **env_kwargs), n_envs=config.n_envs, seed=seed)
    with warnings.catch_warnings():  # SB3 warns that 128 does not divide the rollout size: same for us
        warnings.simplefilter("ignore", UserWarning)
        model = _sb3_ppo(PPO, envs, config, seed)
    model.learn(total_timesteps=config.n_rollouts * config.steps_per_rollout * config.n_envs)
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


def _runs(budget: str) -> list[RunSpec]:
    runs = []
    for implementation in IMPLEMENTATIONS:
        for column, (env_id, env_kwargs) in COLUMNS.items():
            for seed in SEEDS[budget]:
                params = {
                    "implementation": implementation,
                    "column": column,
                    "env_id": env_id,
                    "env_kwargs": env_kwargs,
                    "seed": seed,
                    "eval_episodes": EVAL_EPISODES[budget],
                    "ppo": reference_config(column, budget).params(),
                }
                runs.append(RunSpec("ppo-reference", seed_run_id(implementation, column, seed), params))
    return runs


def _execute(run: RunSpec) -> dict:
    from ..agents import make_agent
    from ..ppo import PPOConfig, evaluate, run_seeds, torch_threads, train

    p = run.params
    config = PPOConfig(**p["ppo"])
    start = time.perf_counter()
    if p["implementation"] == "cnaplib":
        obs_dim, nvec = env_spaces(p["env_id"], p["env_kwargs"])
        torch.manual_seed(p["seed"])
        agent = make_agent("ppo", obs_dim, nvec, seed=p["seed"])
        result = train(agent, p["env_id"], config, seed=p["seed"], eval_episodes=p["eval_episodes"],
                       progress=False, env_kwargs=p["env_kwargs"])
        final, steps = result.final, result.total_steps
    else:
        with torch_threads(1):
            model = train_sb3(p["env_id"], p["env_kwargs"], config, seed=p["seed"])
        final = evaluate(SB3Agent(model), p["env_id"], p["eval_episodes"], seed=run_seeds(p["seed"])[2],
                         env_kwargs=p["env_kwargs"])
        steps = int(model.num_timesteps)
    return {"final": float(final), "total_steps": int(steps), "train_seconds": time.perf_counter() - start}


EXPERIMENT = Experiment(
    "ppo-reference",
    ("ppo-reference",),
    _runs,
    _execute,
    "our PPO baseline and Stable-Baselines3's PPO at the same step-counted budget",
    result_keys=("final", "total_steps"),
)
