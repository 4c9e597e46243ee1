"""Table 4.2.1: PPO, XLVIN-R and XLVIN-B on CartPole, Acrobot and MountainCar (section 4.2.1).

One run trains one agent on one environment with one seed under the dissertation's low-data
budget (:meth:`cnaplib.ppo.PPOConfig.dissertation`), evaluating on 100 test episodes after every
PPO update, and records two numbers per seed:

* ``best-during-training``: the largest of those evaluation means, as the dissertation's code
  reported it (a selection on the test episodes);
* ``final``: the final policy on 100 fresh test episodes, chosen without looking at them.

The experiment ``ppo-reference`` runs Stable-Baselines3's PPO at the same budgets, to check our
baseline against a well-known implementation.
"""

from __future__ import annotations


import numpy as np
import torch

from ..envs import DISSERTATION_ENV_KWARGS, make_env
from .registry import Experiment, RunSpec, slug

AGENT_NAMES = ("ppo", "xlvin-r", "xlvin-b", "ppo-separate", "xlvin-r-separate", "xlvin-b-separate")
"""the rows of Table 4.2.1; the '-separate' ones (not in the dissertation) take the value off the
shared trunk, a critic of its own as SB3 builds it (cnaplib.agents.separate), and train with
``ppo-separate``'s hyperparameters (:func:`cnaplib.agents.separate.separate_ppo_config`)"""

COLUMNS = {
    "CartPole-v1": ("CartPole-v1", DISSERTATION_ENV_KWARGS["CartPole-v1"]),
    "Acrobot-v1": ("Acrobot-v1", {}),
    "MountainCar-v0": ("MountainCar-v0", {}),
    "CartPole-v1-500": ("CartPole-v1", {}),
}
"""column -> (environment id, make kwargs). 'CartPole-v1' has the 200-step limit the dissertation
used (appendix A.4.1); 'CartPole-v1-500' is gymnasium's standard 500-step CartPole-v1."""

SEEDS = {"quick": (0,), "full": (0, 1, 2, 3, 4)}
"""section 4.2.1: 5 seeds; the quick budget runs one"""
EVAL_EPISODES = {"quick": 20, "full": 100}
"""test episodes per evaluation; section 4.2.1: 100"""
DEPTH = 1
"""executor steps (tree depth); the CNAP tables find one step best (section 4.3.3)"""


def seed_run_id(row: str, column: str, seed: int) -> str:
    """'xlvin-r-Acrobot-v1-seed0': the id of the run of one (row, column) cell with one seed."""
    return f"{row}-{slug(column)}-seed{seed}"


def budget_overrides(budget: str, column: str) -> dict:
    """The quick budget keeps the protocol's shape but cuts CartPole's 100 updates to 20."""
    if budget == "quick" and column.startswith("CartPole"):
        return {"updates_per_rollout": 20}
    return {}


def agent_run_params(agent, column, env_id, env_kwargs, seed, *, eval_episodes, ppo, executor, executor_sha256,
                     **extra) -> dict:
    """The parameters of one agent's run on one column, as :func:`_execute` reads them (shared with
    :mod:`cnaplib.experiments.executor_ablation`, whose ``extra`` keys say how it differs)."""
    return {"agent": agent, "column": column, "env_id": env_id, "env_kwargs": env_kwargs, "seed": seed,
            "depth": DEPTH, "eval_episodes": eval_episodes, "ppo": ppo, "executor": executor,
            "executor_sha256": executor_sha256, **extra}


def _runs(budget: str, seeds: tuple[int, ...] | None = None) -> list[RunSpec]:
    """The runs of ``budget`` (``seeds``: other seeds than the budget's, for ``more-seeds``)."""
    from ..agents import AGENTS
    from ..agents.separate import separate_ppo_config
    from ..ppo import PPOConfig
    from ..weights import pretrained_info

    runs = []
    for agent in AGENT_NAMES:
        executor = AGENTS[agent]  # the pretrained executor's name, None for the baseline
        sha256 = pretrained_info(executor)["sha256"] if executor else None
        for column, (env_id, env_kwargs) in COLUMNS.items():
            config = PPOConfig.dissertation(env_id, **budget_overrides(budget, column))
            if agent.endswith("-separate"):
                config = separate_ppo_config(config)
            for seed in SEEDS[budget] if seeds is None else seeds:
                params = agent_run_params(agent, column, env_id, env_kwargs, seed, eval_episodes=EVAL_EPISODES[budget],
                                          ppo=config.params(), executor=executor, executor_sha256=sha256)
                runs.append(RunSpec("table-4.2.1", seed_run_id(agent, column, seed), params))
    return runs


def env_spaces(env_id: str, env_kwargs: dict) -> tuple[int, tuple[int, ...]]:
    """(observation size, action nvec) of ``env_id`` made with ``env_kwargs``: nvec is ``(n,)``
    for Discrete(n), one bin count per dimension for MultiDiscrete (``make_agent`` takes either)."""
    from ..agents import action_nvec

    env = make_env(env_id, **env_kwargs)
    try:
        return int(np.prod(env.observation_space.shape)), action_nvec(env.action_space)
    finally:
        env.close()


def train_and_record(agent_name: str, p: dict, *, eval_greedy: bool = True, compile_planning: bool = False) -> tuple[dict, object]:
    """Train agent ``agent_name`` as run parameters ``p`` say, evaluating after every update.

    ``compile_planning``: compile an XLVIN agent's planner for rollouts and evaluations (see
    :meth:`cnaplib.agents.XLVIN.compile_planning`). Returns the run's result record (training
    curves, both protocols, parameter count) and the :class:`cnaplib.ppo.TrainResult`, for
    experiments that record more.
    """
    from ..agents import make_agent
    from ..ppo import PPOConfig, train

    obs_dim, nvec = env_spaces(p["env_id"], p["env_kwargs"])
    torch.manual_seed(p["seed"])
    agent = make_agent(agent_name, obs_dim, nvec, depth=p["depth"], seed=p["seed"])
    if compile_planning:
        agent.compile_planning()
    result = train(
        agent,
        p["env_id"],
        PPOConfig(**p["ppo"]),
        seed=p["seed"],
        eval_every_update=True,
        eval_episodes=p["eval_episodes"],
        eval_greedy=eval_greedy,
        progress=False,
        env_kwargs=p["env_kwargs"],
    )
    record = result.to_dict()
    record.pop("losses")  # per-update loss parts: large, and not part of any table
    return {
        "train": record,
        "best-during-training": result.best,
        "final": result.final,
        "n_parameters": sum(q.numel() for q in agent.parameters() if q.requires_grad),
        "compiled_planning": compile_planning,
    }, result


RESULT_KEYS = ("best-during-training", "final", "train.eval_means", "train.episode_returns", "train.total_steps")
"""what the reports and chapters read from a run of :func:`train_and_record`"""


def _execute(run: RunSpec) -> dict:
    return train_and_record(run.params["agent"], run.params)[0]


EXPERIMENT = Experiment(
    "table-4.2.1",
    ("table-4.2.1",),
    _runs,
    _execute,
    "PPO, XLVIN-R and XLVIN-B under the dissertation's low-data budget, both protocols",
    result_keys=RESULT_KEYS,
)
