"""Does the executor help? XLVIN-R against three controls that each keep part of it (issue 13, section 3).

XLVIN-R differs from the PPO baseline by its pretrained processor and by three things that come
with it: the TransE loss on its Encoder, heads that read an input twice as wide, and more
trainable parameters. The controls (:mod:`cnaplib.agents.ablations`) take these one at a time:
``xlvin-r-random`` (the same agent, its frozen processor random), ``ppo-transe`` (the baseline plus
TransE, no tree) and ``ppo-wide`` (the baseline with 2k-wide heads and XLVIN-R's parameter count).
The baseline ``ppo`` is declared here too, so every row shares one spec shape.

The environments and budgets are Table 4.2.1's (CartPole with the 200-step limit, Acrobot) and
Table 4.3.1's (MountainCarContinuous with 10 bins, where XLVIN on binned actions is CNAP), each run
recorded by :func:`cnaplib.experiments.table_4_2_1.train_and_record` under both protocols.
:func:`verdicts` says "the executor helps on ENV" only where XLVIN-R is ahead of all three
controls, the 95% bootstrap interval of each difference of means over seeds lying above zero
(:mod:`cnaplib.stats`).
"""

from __future__ import annotations

import numpy as np

from ..envs import DISCRETISED_MCC_ID, DISSERTATION_ENV_KWARGS
from .registry import Experiment, RunSpec, slug
from .table_4_2_1 import RESULT_KEYS, agent_run_params

AGENT_NAMES = ("xlvin-r", "xlvin-r-random", "ppo-transe", "ppo-wide", "ppo")
"""the table's rows: XLVIN-R, its three controls, the baseline"""
CONTROLS = ("xlvin-r-random", "ppo-transe", "ppo-wide")
"""what XLVIN-R must beat for the verdict "the executor helps\""""
MCC_COLUMN = "MountainCarContinuous-v0 (10 bins)"
COLUMNS = {
    "CartPole-v1": ("CartPole-v1", DISSERTATION_ENV_KWARGS["CartPole-v1"]),
    "Acrobot-v1": ("Acrobot-v1", {}),
    MCC_COLUMN: (DISCRETISED_MCC_ID, {"n_bins": 10}),
}
"""column -> (environment id, make kwargs): Table 4.2.1's 200-step CartPole and Acrobot, Table 4.3.1's setting"""
SEEDS = {"quick": (0,), "full": (0, 1, 2, 3, 4)}
"""5 seeds as Tables 4.2.1 and 4.3; the quick budget runs one"""
CONFIDENCE = 0.95
"""level of the bootstrap intervals of the verdicts"""


def run_id(agent: str, column: str, seed: int) -> str:
    """'ppo-wide-Acrobot-v1-seed0'."""
    return f"{agent}-{slug(column)}-seed{seed}"


def column_protocol(column: str, budget: str) -> dict:
    """The PPO config, test episodes and evaluation mode of the table this column comes from."""
    from . import table_4_2_1, table_4_3
    from ..ppo import PPOConfig

    if column == MCC_COLUMN:
        return {"ppo": table_4_3.dissertation_config(budget).params(),
                "eval_episodes": table_4_3.EVAL_EPISODES[budget], "eval_greedy": False}
    env_id = COLUMNS[column][0]
    config = PPOConfig.dissertation(env_id, **table_4_2_1.budget_overrides(budget, column))
    return {"ppo": config.params(), "eval_episodes": table_4_2_1.EVAL_EPISODES[budget], "eval_greedy": True}


def _runs(budget: str) -> list[RunSpec]:
    from ..agents import AGENTS
    from ..weights import pretrained_info

    runs = []
    for agent in AGENT_NAMES:
        executor = AGENTS[agent]  # the executor whose shape it plans with, None for no tree
        pretrained = executor is not None and agent != "xlvin-r-random"
        for column, (env_id, env_kwargs) in COLUMNS.items():
            protocol = column_protocol(column, budget)
            for seed in SEEDS[budget]:
                params = agent_run_params(
                    agent, column, env_id, env_kwargs, seed, eval_episodes=protocol["eval_episodes"],
                    ppo=protocol["ppo"], executor=executor,
                    executor_sha256=pretrained_info(executor)["sha256"] if pretrained else None,
                    eval_greedy=protocol["eval_greedy"],
                    executor_weights=None if executor is None else ("pretrained" if pretrained else "random"))
                runs.append(RunSpec("executor-ablation", run_id(agent, column, seed), params))
    return runs


def _execute(run: RunSpec) -> dict:
    from .table_4_2_1 import train_and_record

    p = run.params
    return train_and_record(p["agent"], p, eval_greedy=p["eval_greedy"])[0]


EXPERIMENT = Experiment(
    "executor-ablation",
    ("executor-ablation",),
    _runs,
    _execute,
    "XLVIN-R against a random processor, PPO + TransE and a parameter-matched wide PPO, both protocols",
    result_keys=RESULT_KEYS,
)


# --------------------------------------------------------------------------------------------
# The verdict: XLVIN-R ahead of every control, with intervals
# --------------------------------------------------------------------------------------------


def bootstrap_difference(a, b, *, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """(mean(a) - mean(b), low, high): the percentile bootstrap interval of the difference of means,
    the seeds of ``a`` and of ``b`` resampled independently (:func:`cnaplib.stats.mean_difference_ci`,
    seeded, so a report prints the same interval every time); NaN bounds with fewer than 2 seeds."""
    from ..stats import check_values, mean_difference_ci

    a, b = check_values(a, "a"), check_values(b, "b")
    low, high = mean_difference_ci(a, b, confidence=confidence)
    return float(a.mean() - b.mean()), low, high


def compare(values: dict[str, np.ndarray | None], column: str) -> list[dict]:
    """One line per control of ``column``: XLVIN-R's mean minus the control's, its bootstrap
    interval, the probability of improvement P(XLVIN-R > control) with its interval, the seeds of
    each, and whether the interval of the difference lies above zero. ``values``: agent ->
    one value per seed, or None where runs are missing (the line then holds NaN)."""
    from ..stats import poi_ci, probability_of_improvement

    ours = values.get("xlvin-r")
    lines = []
    for control in CONTROLS:
        theirs = values.get(control)
        diff = low = high = poi = poi_low = poi_high = np.nan
        ahead = False
        if ours is not None and theirs is not None:
            diff, low, high = bootstrap_difference(ours, theirs)
            ahead = bool(min(len(ours), len(theirs)) >= 2 and low > 0)  # one seed gives no interval
            poi = probability_of_improvement(ours, theirs)
            poi_low, poi_high = poi_ci(ours, theirs)
        lines.append({"column": column, "control": control, "difference": diff, "ci_low": low, "ci_high": high,
                      "poi": poi, "poi_low": poi_low, "poi_high": poi_high,
                      "n_xlvin": 0 if ours is None else len(ours), "n_control": 0 if theirs is None else len(theirs),
                      "ahead": ahead})
    return lines


def comparisons(budget: str | None = None, metric: str = "final", results_dir=None):
    """:func:`compare` for every environment, from the stored results of ``budget`` (default:
    ``full`` where every run has one, else ``quick``), as a DataFrame."""
    import pandas as pd

    from ..report import available_budget, table
    from .store import RESULTS_DIR, load_results

    results_dir = RESULTS_DIR if results_dir is None else results_dir
    budget = available_budget("executor-ablation", results_dir) if budget is None else budget
    table("executor-ablation", budget, results_dir)  # checks the table's wiring and the budget
    results = load_results("executor-ablation", budget, results_dir)

    def per_seed(agent, column):
        ids = [run_id(agent, column, s) for s in SEEDS[budget]]
        return np.array([results[i][metric] for i in ids], dtype=float) if all(i in results for i in ids) else None

    lines = [line for column in COLUMNS for line in compare({a: per_seed(a, column) for a in AGENT_NAMES}, column)]
    return pd.DataFrame(lines).assign(metric=metric, budget=budget)


def verdict(group) -> str:
    """One sentence on one environment from its lines of :func:`compare` (a DataFrame): "the
    executor helps on ENV" only where XLVIN-R is ahead of all three controls."""
    from ..paper import DISPLAY_NAMES

    column = group["column"].iloc[0]
    missing = group[group["n_control"].eq(0) | group["n_xlvin"].eq(0)]
    if len(missing):
        return f"not measured on {column}: runs missing for {', '.join(missing['control'])}"
    if group[["n_xlvin", "n_control"]].min().min() < 2:
        return f"inconclusive on {column}: one seed per agent gives no interval"
    if group["ahead"].all():
        return f"the executor helps on {column}"
    behind = [DISPLAY_NAMES.get(c, c) for c in group.loc[~group["ahead"], "control"]]
    return (f"not shown on {column}: XLVIN-R is not ahead of {'; '.join(behind)} "
            f"with a {CONFIDENCE:.0%} interval of the difference above zero")


def verdicts(budget: str | None = None, metric: str = "final", results_dir=None) -> dict[str, str]:
    """Environment -> :func:`verdict` of its :func:`comparisons`."""
    df = comparisons(budget, metric, results_dir)
    return {column: verdict(group) for column, group in df.groupby("column", sort=False)}
