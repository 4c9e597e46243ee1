"""The executor ablation experiment: its runs, a short run end to end, the bootstrap and the verdicts."""

import itertools

import numpy as np
import pandas as pd
import pytest

from cnaplib.experiments import RunSpec, get_experiment, runs_of
from cnaplib.experiments import executor_ablation as ea
from cnaplib.report import TABLES


def test_runs_cover_every_agent_column_and_seed():
    for budget in ("quick", "full"):
        runs = runs_of("executor-ablation", budget)
        assert len(runs) == len(ea.AGENT_NAMES) * len(ea.COLUMNS) * len(ea.SEEDS[budget])
        cells = {(r.params["agent"], r.params["column"], r.params["seed"]) for r in runs}
        assert cells == set(itertools.product(ea.AGENT_NAMES, ea.COLUMNS, ea.SEEDS[budget]))
    full = {r.run_id: r.params for r in runs_of("executor-ablation", "full")}
    # The PPO protocols are those of Tables 4.2.1 and 4.3.1, run for run.
    t421 = {r.run_id: r.params for r in runs_of("table-4.2.1", "full")}
    t43 = {r.run_id: r.params for r in runs_of("table-4.3", "full")}
    for agent in ("ppo", "xlvin-r"):
        for column in ("CartPole-v1", "Acrobot-v1"):
            ours, theirs = full[ea.run_id(agent, column, 3)], t421[f"{agent}-{column}-seed3"]
            assert {k: ours[k] for k in theirs} == theirs  # the same spec, plus our own keys
        row = "cnap-r" if agent == "xlvin-r" else "ppo"
        ours, theirs = full[ea.run_id(agent, ea.MCC_COLUMN, 3)], t43[f"{row}-bins10-depth1-seed3"]
        for key in ("env_id", "env_kwargs", "depth", "seed", "eval_episodes", "eval_greedy", "ppo", "executor_sha256"):
            assert ours[key] == theirs[key], key
    random_run = full[ea.run_id("xlvin-r-random", "Acrobot-v1", 0)]
    assert random_run["executor_weights"] == "random" and random_run["executor_sha256"] is None
    assert TABLES["executor-ablation"].rows == ea.AGENT_NAMES


@pytest.mark.parametrize("agent", ["ppo-transe", "ppo-wide"])
def test_a_short_run_records_both_protocols(agent):
    spec = next(r for r in runs_of("executor-ablation", "quick") if r.params["agent"] == agent and r.params["column"] == "CartPole-v1")
    p = {**spec.params, "eval_episodes": 2, "ppo": {**spec.params["ppo"], "updates_per_rollout": 2, "episodes_per_rollout": 2, "n_envs": 2}}
    record = get_experiment("executor-ablation").execute(RunSpec("executor-ablation", spec.run_id, p))
    assert np.isfinite(record["final"]) and np.isfinite(record["best-during-training"])
    assert record["best-during-training"] >= max(record["train"]["eval_means"]) - 1e-9
    assert record["n_parameters"] > 0


def test_bootstrap_difference_against_exact_answers():
    # Constant samples: every resample has the same means, so the interval is the point.
    d, low, high = ea.bootstrap_difference([3.0, 3.0, 3.0], [1.0, 1.0])
    assert d == low == high == 2.0
    # Two seeds each: the resampled mean of each takes {min, mid, max} with probabilities 1/4, 1/2, 1/4,
    # so the difference's 2.5% and 97.5% quantiles are (min a - max b) and (max a - min b).
    d, low, high = ea.bootstrap_difference([0.0, 10.0], [0.0, 1.0])
    assert d == pytest.approx(4.5) and low == pytest.approx(-1.0) and high == pytest.approx(10.0)
    # Large samples: the interval approaches the normal one, mean diff +- 1.96 * se.
    rng = np.random.default_rng(0)
    a, b = rng.normal(1, 1, 400), rng.normal(0, 1, 400)
    d, low, high = ea.bootstrap_difference(a, b)
    se = np.sqrt(a.var() / len(a) + b.var() / len(b))
    assert low == pytest.approx(d - 1.96 * se, abs=0.03) and high == pytest.approx(d + 1.96 * se, abs=0.03)
    # One seed: no interval.
    assert np.isnan(ea.bootstrap_difference([1.0], [2.0, 3.0])[1:]).all()
    with pytest.raises(ValueError, match="confidence"):
        ea.bootstrap_difference([1.0, 2.0], [2.0, 3.0], confidence=1.5)
    with pytest.raises(ValueError, match="at least one value"):
        ea.bootstrap_difference([], [2.0])


def _verdict(values):
    return ea.verdict(pd.DataFrame(ea.compare(values, "Acrobot-v1")))


def test_verdict_needs_xlvin_ahead_of_all_three_controls():
    ahead = {"xlvin-r": np.array([-80.0, -82, -79, -81, -80])}
    behind = {c: np.array([-100.0, -102, -99, -101, -100]) for c in ea.CONTROLS}
    assert _verdict({**ahead, **behind}) == "the executor helps on Acrobot-v1"
    lines = pd.DataFrame(ea.compare({**ahead, **behind}, "Acrobot-v1"))
    assert (lines.poi == 1.0).all() and (lines.poi_low == 1.0).all()  # every pair of seeds favours XLVIN-R
    # One control as good as XLVIN-R: the verdict names it and says not shown.
    tied = {**ahead, **behind, "ppo-transe": ahead["xlvin-r"] + np.array([3.0, -3, 2, -2, 0])}
    text = _verdict(tied)
    assert text.startswith("not shown") and "PPO + TransE" in text and "wide" not in text
    # One seed: no interval, so no verdict either way.
    one = {k: v[:1] for k, v in {**ahead, **behind}.items()}
    assert _verdict(one).startswith("inconclusive")
    # Missing runs.
    assert _verdict({**ahead, "ppo-wide": behind["ppo-wide"]}).startswith("not measured")
