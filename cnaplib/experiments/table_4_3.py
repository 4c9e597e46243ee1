"""Tables 4.3.1-4.3.3: CNAP on MountainCarContinuous-v0 with discretised actions (section 4.3).

CNAP is XLVIN (:mod:`cnaplib.agents`) acting through :class:`cnaplib.envs.DiscretiseActions`:
the continuous force becomes N bins, the latent tree expands all N at every node. CNAP-R plans
with the executor pretrained on Erdős–Rényi MDPs, CNAP-B with the binary-tree one; the baseline
is the discretised PPO agent. One experiment, ``table-4.3``, holds every run the three tables
need (Table 4.3.1 is the 10-bin, one-step column shared by the other two):

* agents ppo, cnap-r, cnap-b with 5, 10 and 15 bins and one message-passing step (Table 4.3.2);
* cnap-r and cnap-b with 10 bins and 2 or 3 steps (Table 4.3.3).
* beyond the dissertation, ``ppo-separate`` (5, 10, 15 bins) and ``cnap-r-separate`` (10 bins,
  one step): the value from a critic of its own (:mod:`cnaplib.agents.separate`).

The budget is the dissertation's for this environment (its code: 20 rollouts of 5 episodes over
5 environments, one PPO update after each, 100 training episodes); as in its code, evaluations
*sample* actions from the policy. Each run records both protocols of Table 4.2.1 (see
:mod:`cnaplib.experiments.table_4_2_1`): ``best-during-training`` and ``final``.
"""

from __future__ import annotations


import numpy as np

from ..envs import DISCRETISED_MCC_ID
from .registry import Experiment, RunSpec
from .table_4_2_1 import RESULT_KEYS

AGENT_NAMES = ("ppo", "cnap-r", "cnap-b")
"""the rows of Tables 4.3.1 and 4.3.2"""
AGENT_OF = {"ppo": "ppo", "cnap-r": "xlvin-r", "cnap-b": "xlvin-b", "ppo-separate": "ppo-separate", "cnap-r-separate": "xlvin-r-separate"}
"""row -> the cnaplib.agents name: CNAP's planner is XLVIN's, on binned actions"""
SEPARATE_ROWS = ("ppo-separate", "cnap-r-separate")
"""rows not in the dissertation: a critic of its own (cnaplib.agents.separate), ``ppo-separate``'s
hyperparameters; ppo-separate at every bin count, cnap-r-separate at Table 4.3.1's setting only"""
BINS = (5, 10, 15)
"""Table 4.3.2: action bins per dimension"""
DEPTHS = (1, 2, 3)
"""Table 4.3.3: message-passing steps (tree depth)"""
MAIN_BINS, MAIN_DEPTH = 10, 1
"""Table 4.3.1's setting, shared by the other two tables"""

SEEDS = {"quick": (0,), "full": (0, 1, 2, 3, 4)}
"""section 4.3: 5 seeds; the quick budget runs one"""
EVAL_EPISODES = {"quick": 10, "full": 100}
"""test episodes per evaluation; the dissertation: 100"""
QUICK_ROLLOUTS = 2
"""the quick budget keeps the protocol's shape but stops after 2 of the 20 rollouts"""
QUICK_MAX_DEPTH = 2
"""and leaves out the 3-step trees (1,111 nodes per state): one of their PPO updates alone takes
about a minute on one core"""
COMPILE_DEPTH = 3
"""trees this deep compile their planner (``XLVIN.compile_planning``)"""


def settings() -> list[tuple[str, int, int]]:
    """Every (row, bins, depth) some table needs, each once."""
    out = [(row, bins, MAIN_DEPTH) for row in AGENT_NAMES for bins in BINS]
    out += [(row, MAIN_BINS, depth) for row in AGENT_NAMES[1:] for depth in DEPTHS if depth != MAIN_DEPTH]
    out += [("ppo-separate", bins, MAIN_DEPTH) for bins in BINS] + [("cnap-r-separate", MAIN_BINS, MAIN_DEPTH)]
    return out


def run_id(row: str, bins: int, depth: int, seed: int) -> str:
    """'cnap-r-bins10-depth1-seed0': the id of one run (the baseline has no tree, depth 1)."""
    return f"{row}-bins{bins}-depth{depth}-seed{seed}"


def dissertation_config(budget: str):
    """PPOConfig of section 4.3 (the Acrobot/MountainCar budget of section 4.2.1), cut in quick."""
    from ..ppo import PPOConfig

    overrides = {"n_rollouts": QUICK_ROLLOUTS} if budget == "quick" else {}
    return PPOConfig.dissertation(DISCRETISED_MCC_ID, **overrides)


def _runs(budget: str) -> list[RunSpec]:
    from ..agents import AGENTS
    from ..weights import pretrained_info

    from ..agents.separate import separate_ppo_config

    config = dissertation_config(budget).params()
    separate_config = separate_ppo_config(dissertation_config(budget)).params()
    runs = []
    for row, bins, depth in settings():
        if budget == "quick" and depth > QUICK_MAX_DEPTH:
            continue
        executor = AGENTS[AGENT_OF[row]]
        for seed in SEEDS[budget]:
            params = {
                "agent": row,
                "env_id": DISCRETISED_MCC_ID,
                "env_kwargs": {"n_bins": bins},
                "n_bins": bins,
                "depth": depth,
                "seed": seed,
                "eval_episodes": EVAL_EPISODES[budget],
                "eval_greedy": False,
                "ppo": separate_config if row in SEPARATE_ROWS else config,
                "executor": executor,
                "executor_sha256": pretrained_info(executor)["sha256"] if executor else None,
            }
            runs.append(RunSpec("table-4.3", run_id(row, bins, depth, seed), params))
    return runs


def _execute(run: RunSpec) -> dict:
    from .table_4_2_1 import train_and_record

    p = run.params
    # 3-step trees (1,111 nodes per state) compile their planner: 2x faster rollouts and evaluations
    # here, the same function to float rounding; 1- and 2-step trees would not earn the compile time.
    compile_planning = p["agent"] != "ppo" and p["depth"] >= COMPILE_DEPTH
    record, result = train_and_record(AGENT_OF[p["agent"]], p, eval_greedy=p["eval_greedy"], compile_planning=compile_planning)
    returns = np.asarray(result.episode_returns)
    # An episode that reaches the flag returns > 0: +100 against at most 99.9 of action cost.
    return {**record, "training_goals": int((returns > 0).sum())}


EXPERIMENT = Experiment(
    "table-4.3",
    ("table-4.3.1", "table-4.3.2", "table-4.3.3"),
    _runs,
    _execute,
    "discretised PPO, CNAP-R and CNAP-B on MountainCarContinuous: bins and message-passing steps",
    result_keys=(*RESULT_KEYS, "training_goals"),
)
