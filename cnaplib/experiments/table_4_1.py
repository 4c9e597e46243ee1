"""Table 4.1: the pretrained executor on ten graph families and three sizes (section 4.1).

One run per (family, size) scores the shipped ``erdos-renyi-20x5`` executor on fresh test graphs:
the MSE of its values and the accuracy of its greedy policy against value iteration's, per
graph, beside a baseline that plans nothing. Tables 4.1.1-4.1.3 are its three sizes.
"""

from __future__ import annotations

import numpy as np

from ..mdp import GRAPH_FAMILIES, greedy_policy, random_mdps, stack_mdps, value_iteration_batch
from ..threads import torch_threads
from .registry import Experiment, RunSpec

TABLE_4_1_EXECUTOR = "erdos-renyi-20x5"
TABLE_4_1_SIZES = ((20, 5), (50, 10), (100, 20))
N_TEST_GRAPHS = {"quick": 5, "full": 40}
"""test graphs per cell; section 4.1: 'Each test set contains 40 randomly generated test graphs'"""
TEST_SEED = 2026  # the training graphs use seed 0 and validation [0, 1]: these never coincide


def size_label(n_states: int, n_actions: int) -> str:
    """The column label of a graph size, e.g. ``'20x5'``."""
    return f"{n_states}x{n_actions}"


def _table_4_1_runs(budget: str) -> list[RunSpec]:
    """One run per (family, size): 10 families at 20x5, 50x10 and 100x20."""
    runs = []
    sha256 = _executor_sha256(TABLE_4_1_EXECUTOR)
    for n_states, n_actions in TABLE_4_1_SIZES:
        for index, family in enumerate(GRAPH_FAMILIES):
            params = {
                "family": family,
                "n_states": n_states,
                "n_actions": n_actions,
                "n_graphs": N_TEST_GRAPHS[budget],
                # Child i of this seed is the same graph under every n_graphs: the quick graphs
                # are the first full graphs.
                "seed": [TEST_SEED, index, n_states, n_actions],
                "structure": "shared",
                "executor": TABLE_4_1_EXECUTOR,
                "executor_sha256": sha256,
            }
            runs.append(RunSpec("table-4.1", f"{family}-{size_label(n_states, n_actions)}", params))
    return runs


def _executor_sha256(name: str) -> str | None:
    """The sha256 the shipped executor's JSON records, or None where it is not there yet.

    It is part of every run's spec, so retrained weights make the old results stale.
    """
    from ..weights import pretrained_info

    try:
        return pretrained_info(name)["sha256"]
    except FileNotFoundError:
        return None


def _load_executor(name: str):
    """The shipped executor ``name`` and its sha256 (``load_pretrained`` checks the file has it)."""
    from ..weights import load_pretrained, pretrained_info

    return load_pretrained(name), pretrained_info(name)["sha256"]


def _threads_for(size: int):
    """One torch thread for small batches, torch's default for large ones.

    Measured on two shared cores: at 40 graphs of 20x5, two threads took 49 s against 2.5 s
    for one (the threads wait on each other over tiny tensors); at 100x20 two threads take
    about 60% of one thread's time. ``size`` is graphs x states x actions.
    """
    return torch_threads(1 if size < 50_000 else None)


def _table_4_1_execute(run: RunSpec) -> dict:
    """Score the executor on the run's fresh test graphs, all in one batched call.

    Records per graph: the executor's MSE of V and policy accuracy (``evaluate_executor``), the
    value-iteration steps it was rolled out for, and a baseline that plans nothing: the accuracy
    of acting greedily on the immediate reward alone, ``argmax_a r(s, a)``.
    """
    from ..executor import evaluate_executor

    p = run.params
    executor, sha256 = _load_executor(p["executor"])
    if sha256 != p["executor_sha256"]:
        raise RuntimeError(f"executor {p['executor']!r} has sha256 {sha256}, but this run was declared for {p['executor_sha256']}")
    mdps = random_mdps(p["family"], p["n_graphs"], p["n_states"], p["n_actions"], seed=p["seed"], structure=p["structure"])
    with _threads_for(p["n_graphs"] * p["n_states"] * p["n_actions"]):
        scores = evaluate_executor(executor, mdps)
    vi = value_iteration_batch(*stack_mdps(mdps), eps=executor.config.eps)  # the same targets evaluate_executor uses
    # Greedy on V = 0 is argmax_a r(s, a): what a planner that looks no step ahead would do.
    baseline = np.array([100.0 * np.mean(greedy_policy(m, np.zeros(m.n_states)) == pi) for m, pi in zip(mdps, vi.policy)])
    return {
        "executor": {"name": p["executor"], "sha256": sha256},
        "per_graph": {
            "mse": scores.mse.tolist(),
            "accuracy": scores.accuracy.tolist(),
            "reward-greedy-accuracy": baseline.tolist(),
            "n_iterations": scores.n_iterations.tolist(),
        },
        "mean_n_iterations": float(np.mean(scores.n_iterations)),
    }


EXPERIMENT = Experiment(
    "table-4.1",
    ("table-4.1.1", "table-4.1.2", "table-4.1.3"),
    _table_4_1_runs,
    _table_4_1_execute,
    "the pretrained erdos-renyi-20x5 executor on fresh graphs of 10 families at 20x5, 50x10, 100x20",
    result_keys=("per_graph.mse", "per_graph.accuracy", "per_graph.reward-greedy-accuracy", "per_graph.n_iterations"),
)
