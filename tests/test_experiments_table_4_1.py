"""Table 4.1's experiment: its declared cells and what one run records."""

from __future__ import annotations

import numpy as np
import pytest

from cnaplib import experiments
from cnaplib.experiments import reproduce, table_4_1
from cnaplib.io import read_json
from cnaplib.mdp import GRAPH_FAMILIES, random_mdps
from fixtures_table_4_1 import small_table_4_1, tiny_executor  # noqa: F401 (pytest fixtures)


def policy_iteration(mdp) -> np.ndarray:
    """The optimal policy by policy iteration: exact evaluation by a linear solve, then improvement."""
    s = np.arange(mdp.n_states)
    policy = np.zeros(mdp.n_states, dtype=int)
    while True:
        v = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * mdp.transitions[policy, s, :], mdp.rewards[s, policy])
        q = mdp.rewards + mdp.gamma * np.einsum("ast,t->sa", mdp.transitions, v)
        better = q.argmax(axis=1)
        if np.all(q[s, better] <= q[s, policy] + 1e-12):
            return policy
        policy = better


def test_table_4_1_declares_every_cell():
    for budget, n in (("quick", 5), ("full", 40)):
        runs = experiments.runs_of("table-4.1", budget)
        assert len(runs) == 30
        cells = {(r.params["family"], r.params["n_states"], r.params["n_actions"]) for r in runs}
        assert cells == {(f, s, a) for f in GRAPH_FAMILIES for s, a in ((20, 5), (50, 10), (100, 20))}
        assert {r.params["n_graphs"] for r in runs} == {n}
        # test graphs never reuse the training seed (0) or the validation seed ([0, 1])
        assert all(r.params["seed"][0] == 2026 for r in runs)


def test_table_4_1_run_records_raw_per_graph_values(tmp_path, small_table_4_1):
    reproduce("table-4.1", "quick", tmp_path, progress=False, run_ids=["line-20x5"])
    r = read_json(tmp_path / "quick" / "table-4.1" / "line-20x5.json")
    n = small_table_4_1
    per_graph = r["per_graph"]
    assert {k: len(v) for k, v in per_graph.items()} == {k: n for k in ("mse", "accuracy", "reward-greedy-accuracy", "n_iterations")}
    assert r["executor"]["name"] == "erdos-renyi-20x5" and len(r["executor"]["sha256"]) == 64
    assert r["spec"]["params"]["executor_sha256"] == r["executor"]["sha256"]
    assert r["mean_n_iterations"] == pytest.approx(np.mean(per_graph["n_iterations"]))
    # the baseline, recomputed independently: argmax_a r(s, a) against the optimal policy that
    # policy iteration finds with exact linear solves (no value iteration, no library greedy)
    mdps = random_mdps("line", n, 20, 5, seed=[2026, list(GRAPH_FAMILIES).index("line"), 20, 5])
    expected = [100 * np.mean(m.rewards.argmax(axis=1) == policy_iteration(m)) for m in mdps]
    assert per_graph["reward-greedy-accuracy"] == pytest.approx(expected)
    assert all(0 <= a <= 100 for a in per_graph["accuracy"]) and all(m >= 0 for m in per_graph["mse"])


def test_changed_executor_makes_results_stale(tmp_path, small_table_4_1, monkeypatch):
    reproduce("table-4.1", "quick", tmp_path, progress=False, run_ids=["star-20x5"])
    assert "star-20x5" in experiments.load_results("table-4.1", "quick", tmp_path)
    monkeypatch.setattr(table_4_1, "_executor_sha256", lambda name: "0" * 64)
    assert "star-20x5" not in experiments.load_results("table-4.1", "quick", tmp_path)
