"""Tables 4.2.1 and 4.3.1 under the protocol as the dissertation's code ran it, and an ablation.

Three experiments (:mod:`cnaplib.as_coded` holds the protocol and its switches):

* ``table-4.2.1-as-coded``: PPO, XLVIN-R and XLVIN-B on CartPole (200 steps, which is gymnasium's
  CartPole-v0: the same dynamics and limit), Acrobot and MountainCar, every difference switched on;
* ``table-4.3.1-as-coded``: PPO, CNAP-R and CNAP-B on MountainCarContinuous with 10 bins placed
  as ``numpy.linspace(-1, 1, 10)`` (the code's; ours are interval centres), one step;
* ``as-coded-ablation``: PPO and XLVIN-R on CartPole, from our default protocol, with one
  difference (group) switched on at a time (:data:`VARIANTS`), all of them (``as-coded``), and the
  two readings of the text the code settles: ``num_mini_batch`` as a count, the NormaliseWrapper.

Every run records both metrics, ``best-during-training`` (the largest per-update evaluation, by
the run's evaluation protocol) and ``final`` (ours: 100 fresh test episodes). Seeds: ours, 0-4.
The original's default seed is 11111 and its ``set_seed`` is guarded by ``if seed:`` (utils.py:8),
so its seed 0 runs unseeded; we seed every run, seed 0 included.
"""

from __future__ import annotations

import dataclasses

from ..envs import DISSERTATION_ENV_KWARGS
from .registry import Experiment, RunSpec
from .table_4_2_1 import seed_run_id

ROWS_4_2_1 = ("ppo", "xlvin-r", "xlvin-b")
"""the rows of table-4.2.1-as-coded (a ``ppo-separate`` row can be added here)"""
COLUMNS_4_2_1 = {
    "CartPole-v1": ("CartPole-v1", DISSERTATION_ENV_KWARGS["CartPole-v1"]),
    "Acrobot-v1": ("Acrobot-v1", {}),
    "MountainCar-v0": ("MountainCar-v0", {}),
}
"""column -> (environment id, make kwargs): Table 4.2.1's; CartPole with its 200-step limit"""
ROWS_4_3_1 = ("ppo", "cnap-r", "cnap-b")
"""the rows of table-4.3.1-as-coded"""
AGENT_OF = {"ppo": "ppo", "cnap-r": "xlvin-r", "cnap-b": "xlvin-b", "xlvin-r": "xlvin-r", "xlvin-b": "xlvin-b"}
"""row -> the agent built (CNAP's planner is XLVIN's, on binned actions)"""
MCC_BINS, MCC_DEPTH = 10, 1
"""Table 4.3.1's setting"""
COLUMN_4_3_1 = "10 bins"
"""table-4.3.1-as-coded's single column"""

ABLATION_AGENTS = ("ppo", "xlvin-r")
"""the ablation's columns"""
ABLATION_ENV = ("CartPole-v1", DISSERTATION_ENV_KWARGS["CartPole-v1"])

VARIANTS: dict[str, tuple[dict, dict, tuple[str, ...]]] = {
    "default": ({}, {}, ABLATION_AGENTS),
    "lr-1e-3": ({"lr": 1e-3}, {}, ABLATION_AGENTS),
    "epochs-minibatches": ({"ppo_epochs": 1, "minibatch_size": 128, "drop_last": True}, {}, ABLATION_AGENTS),
    "mc-returns": ({"gae_lambda": 1.0, "bootstrap_truncated": False}, {}, ABLATION_AGENTS),
    "clipped-value-loss": ({"clip_value_loss": True, "value_coef": 0.25}, {}, ABLATION_AGENTS),
    "running-evaluation": ({}, {"eval_protocol": "running"}, ABLATION_AGENTS),
    "transe-baseline": ({}, {"baseline_transe": True}, ("ppo",)),
    "transe-data": ({}, {"transe_data": "batch"}, ("xlvin-r",)),
    "encoder-widths": ({}, {"encoder": "as-coded"}, ABLATION_AGENTS),
    "max-aggregation": ({}, {"aggregation": "joint-max"}, ("xlvin-r",)),
    "as-coded": (None, None, ABLATION_AGENTS),
    "minibatch-count": ({"ppo_epochs": 1, "drop_last": True}, {"minibatch_count": 128}, ABLATION_AGENTS),
    "normalise": ({"normalise": True}, {}, ABLATION_AGENTS),
}
"""ablation row -> (PPOConfig overrides, Protocol overrides, the agents it applies to); ``None``:
every as-coded setting. From our default protocol each row switches one difference (group) to
the code's setting. Left out on CartPole, as they change nothing there: resetting the envs at
every rollout (CartPole has one rollout) and CartPole-v0 (our CartPole column is the same
environment). The last two rows test the text's two readings from the default protocol:
``num_mini_batch = 128`` as a count (one epoch, ``drop_last``, ``n // 128`` transitions per
minibatch) and the NormaliseWrapper on (observations and returns normalised)."""

RUN_ORDER = ("default", "as-coded", "encoder-widths", "lr-1e-3", "epochs-minibatches", "mc-returns", "clipped-value-loss",
             "running-evaluation", "transe-baseline", "transe-data", "minibatch-count", "normalise", "max-aggregation")
"""the order the ablation's runs execute in (the most telling first, for a sweep cut short); the
table keeps VARIANTS' order. 'max-aggregation' comes last: with our executor, which has no
LayerNorm, the max over the children commutes with the residual sum, so it can change nothing
but float rounding (a test checks it)"""

SEEDS = {"quick": (0,), "full": (0, 1, 2, 3, 4)}
"""our seeds; the quick budget runs one"""
EVAL_EPISODES = {"quick": 20, "full": 100}
"""episodes per evaluation (the running evaluation stops at the first count >= this)"""
QUICK_CARTPOLE_UPDATES = 20
"""the quick budget cuts CartPole's 100 updates to 20 (as table-4.2.1's)"""
QUICK_ROLLOUTS = 2
"""and the 20 rollouts of the other environments to 2"""
MCC_LINSPACE_ID = "cnaplib/DiscretisedMountainCarContinuousLinspace-v0"
"""MountainCarContinuous-v0 behind ``DiscretiseActions(n_bins, bins="linspace")`` (env.py:34)"""


def register_linspace_env() -> None:
    """Register :data:`MCC_LINSPACE_ID` with gymnasium (once): the 999-step limit of
    MountainCarContinuous-v0, forces ``linspace(-1, 1, n_bins)``."""
    import gymnasium as gym

    if MCC_LINSPACE_ID not in gym.registry:
        gym.register(MCC_LINSPACE_ID, entry_point=_make_linspace_mcc, max_episode_steps=999)


def _make_linspace_mcc(n_bins: int = MCC_BINS, render_mode=None):
    from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv

    from ..envs import DiscretiseActions

    return DiscretiseActions(Continuous_MountainCarEnv(render_mode=render_mode), n_bins, bins="linspace")


def protocol_for(agent: str, overrides: dict | None):
    """The Protocol of ``agent``: ``overrides`` on ours, or (None) every as-coded setting, less
    the settings that need a tree where the agent has none."""
    from ..as_coded import AS_CODED, Protocol

    if overrides is None:
        return AS_CODED if AGENT_OF[agent] != "ppo" else dataclasses.replace(AS_CODED, aggregation="per-action")
    return Protocol(**overrides)


def ppo_params(env_id: str, budget: str, overrides: dict | None) -> dict:
    """PPOConfig.dissertation for ``env_id``, cut at the quick budget, with ``overrides`` (None:
    every as-coded setting)."""
    from ..as_coded import AS_CODED_PPO
    from ..ppo import PPOConfig

    cut = {}
    if budget == "quick":
        cut = {"updates_per_rollout": QUICK_CARTPOLE_UPDATES} if env_id.startswith("CartPole") else {"n_rollouts": QUICK_ROLLOUTS}
    return PPOConfig.dissertation(env_id, **cut, **(AS_CODED_PPO if overrides is None else overrides)).params()


def _params(agent, column, env_id, env_kwargs, seed, budget, ppo_overrides, protocol_overrides, depth=1, greedy=True) -> dict:
    from ..agents import AGENTS
    from ..weights import pretrained_info

    executor = AGENTS[AGENT_OF[agent]]
    return {
        "agent": AGENT_OF[agent],
        "row": agent,
        "column": column,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "seed": seed,
        "depth": depth,
        "eval_episodes": EVAL_EPISODES[budget],
        "eval_greedy": greedy,
        "ppo": ppo_params(env_id, budget, ppo_overrides),
        "protocol": protocol_for(agent, protocol_overrides).params(),
        "executor": executor,
        "executor_sha256": pretrained_info(executor)["sha256"] if executor else None,
    }


def runs_4_2_1(budget: str, seeds: tuple[int, ...] | None = None) -> list[RunSpec]:
    """The runs of ``budget`` (``seeds``: other seeds than the budget's, for ``more-seeds``)."""
    return [RunSpec("table-4.2.1-as-coded", seed_run_id(row, column, seed),
                    _params(row, column, env_id, env_kwargs, seed, budget, None, None))
            for row in ROWS_4_2_1 for column, (env_id, env_kwargs) in COLUMNS_4_2_1.items()
            for seed in (SEEDS[budget] if seeds is None else seeds)]


def run_id_4_3_1(row: str, seed: int) -> str:
    return f"{row}-bins{MCC_BINS}-depth{MCC_DEPTH}-seed{seed}"


def runs_4_3_1(budget: str) -> list[RunSpec]:
    kwargs = {"n_bins": MCC_BINS}
    return [RunSpec("table-4.3.1-as-coded", run_id_4_3_1(row, seed),
                    _params(row, COLUMN_4_3_1, MCC_LINSPACE_ID, kwargs, seed, budget, None, None, MCC_DEPTH, greedy=False))
            for row in ROWS_4_3_1 for seed in SEEDS[budget]]


def ablation_run_id(variant: str, agent: str, seed: int) -> str:
    return f"{agent}-{variant}-seed{seed}"


def runs_ablation(budget: str) -> list[RunSpec]:
    env_id, env_kwargs = ABLATION_ENV
    runs = []
    assert sorted(RUN_ORDER) == sorted(VARIANTS)
    for variant in RUN_ORDER:
        ppo_overrides, protocol_overrides, agents = VARIANTS[variant]
        for agent in agents:
            for seed in SEEDS[budget]:
                p = _params(agent, "CartPole-v1", env_id, env_kwargs, seed, budget, ppo_overrides, protocol_overrides)
                runs.append(RunSpec("as-coded-ablation", ablation_run_id(variant, agent, seed), {**p, "variant": variant}))
    return runs


def execute(run: RunSpec) -> dict:
    from ..as_coded import run_record

    register_linspace_env()
    return run_record(run.params)


RESULT_KEYS = ("best-during-training", "final", "train.eval_means", "train.episode_returns", "train.total_steps")

EXPERIMENT = Experiment(
    "table-4.2.1-as-coded", ("table-4.2.1-as-coded",), runs_4_2_1, execute,
    "Table 4.2.1 under the protocol as the dissertation's code ran it, both metrics", result_keys=RESULT_KEYS,
)
EXPERIMENT_4_3_1 = Experiment(
    "table-4.3.1-as-coded", ("table-4.3.1-as-coded",), runs_4_3_1, execute,
    "Table 4.3.1 (10 linspace bins, one step) under the protocol as the code ran it", result_keys=RESULT_KEYS,
)
EXPERIMENT_ABLATION = Experiment(
    "as-coded-ablation", ("as-coded-ablation",), runs_ablation, execute,
    "CartPole: our protocol with one as-coded difference switched on at a time", result_keys=RESULT_KEYS,
)
