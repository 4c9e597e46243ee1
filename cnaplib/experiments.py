"""Declared experiments, the runner that reproduces them, and the results store.

An :class:`Experiment` is a list of runs (:class:`RunSpec`) and a function that executes one.
:func:`reproduce` executes every run that has no result yet and writes each result as one JSON
file, atomically, at ``results_dir/<budget>/<experiment>/<run_id>.json``: an interrupted
reproduction leaves only complete files, and a rerun resumes where it stopped. :mod:`cnaplib.report`
reads the files back and turns them into tables beside the dissertation's numbers.

Every experiment has two budgets (:data:`BUDGETS`): ``quick`` (minutes on two CPU cores: CI,
notebooks) and ``full`` (the dissertation's protocol). The environment variable ``CNAP_BUDGET``
selects one for notebooks and the command line alike; ``quick`` is the default.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import torch
from tqdm import tqdm  # text bars; tqdm.auto warns where ipywidgets is absent

import cnaplib

from .io import atomic_write_json, read_json
from .threads import torch_threads
from .mdp import GRAPH_FAMILIES, greedy_policy, random_mdps, stack_mdps, value_iteration_batch

BUDGETS = ("quick", "full")
BUDGET_ENV = "CNAP_BUDGET"
RESULTS_DIR = Path(cnaplib.__file__).resolve().parent.parent / "results"

# --------------------------------------------------------------------------------------------
# Budgets
# --------------------------------------------------------------------------------------------


def check_budget(budget: str) -> str:
    """Return ``budget`` if it is one of :data:`BUDGETS`, else raise ValueError."""
    if budget not in BUDGETS:
        raise ValueError(f"budget must be one of {list(BUDGETS)}, got {budget!r}")
    return budget


def current_budget() -> str:
    """The budget the environment variable ``CNAP_BUDGET`` selects (``quick`` when it is unset)."""
    value = os.environ.get(BUDGET_ENV, "quick")
    if value not in BUDGETS:
        raise ValueError(f"environment variable {BUDGET_ENV} must be one of {list(BUDGETS)}, got {value!r}")
    return value


def resolve_budget(budget: str | None) -> str:
    """``budget`` checked, or :func:`current_budget` when it is None."""
    return current_budget() if budget is None else check_budget(budget)


# --------------------------------------------------------------------------------------------
# Declarations
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment: a stable id and the parameters that fully determine it."""

    experiment: str
    """the experiment it belongs to"""
    run_id: str
    """stable id, unique within the experiment; the result file is ``<run_id>.json``"""
    params: dict[str, Any] = field(default_factory=dict)
    """JSON-serialisable parameters (ints, floats, strings, lists of them)"""

    def to_dict(self) -> dict:
        """The spec as plain JSON data, exactly as it is stored (and compared) in a result file."""
        return json.loads(json.dumps({"experiment": self.experiment, "run_id": self.run_id, "params": self.params}))


@dataclass(frozen=True)
class Experiment:
    """A declared experiment: which runs it has under a budget and how one run is executed."""

    name: str
    """its id, e.g. 'table-4.1'; also the results folder name"""
    tables: tuple[str, ...]
    """the report tables it feeds (names in cnaplib.report.TABLES)"""
    runs: Callable[[str], list[RunSpec]]
    """budget -> the runs of that budget"""
    execute: Callable[[RunSpec], dict]
    """run -> its JSON-serialisable result (per-item raw values, provenance of its inputs)"""
    description: str = ""
    """one line on what it measures"""


EXPERIMENTS: dict[str, Experiment] = {}
"""every declared experiment, by name"""


def get_experiment(name: str) -> Experiment:
    """The experiment called ``name``; ValueError listing the valid names otherwise."""
    if name not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {list(EXPERIMENTS)}, got {name!r}")
    return EXPERIMENTS[name]


def runs_of(name: str, budget: str | None = None) -> list[RunSpec]:
    """The runs of experiment ``name`` under ``budget``, with unique run ids checked."""
    experiment = get_experiment(name)
    runs = experiment.runs(resolve_budget(budget))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        raise ValueError(f"experiment {name!r} declares duplicate run ids: {sorted(i for i in set(ids) if ids.count(i) > 1)}")
    return runs


# --------------------------------------------------------------------------------------------
# The results store and the runner
# --------------------------------------------------------------------------------------------


def result_path(name: str, budget: str, run_id: str, results_dir: str | Path = RESULTS_DIR) -> Path:
    """Where the result of one run lives: ``results_dir/<budget>/<experiment>/<run_id>.json``."""
    return Path(results_dir) / check_budget(budget) / name / f"{run_id}.json"


def _stored_result(path: Path, run: RunSpec) -> dict | None:
    """The result at ``path`` if it exists, parses and was made by ``run``'s exact spec."""
    if not path.exists():
        return None
    try:
        result = read_json(path)
    except (OSError, json.JSONDecodeError):
        return None  # unreadable: treat as missing, it will be redone
    return result if result.get("spec") == run.to_dict() else None


def load_results(name: str, budget: str | None = None, results_dir: str | Path = RESULTS_DIR) -> dict[str, dict]:
    """The stored results of experiment ``name`` under ``budget``, by run id.

    Only results whose stored spec equals the current declaration count: a result made under
    other parameters is stale and left out, never reported as if it were current.
    """
    budget = resolve_budget(budget)
    out = {}
    for run in runs_of(name, budget):
        result = _stored_result(result_path(name, budget, run.run_id, results_dir), run)
        if result is not None:
            out[run.run_id] = result
    return out


def _command(name: str, budget: str, results_dir: Path) -> str:
    cmd = f"python -m cnaplib reproduce {name} --budget {budget}"
    if results_dir.resolve() != RESULTS_DIR.resolve():
        cmd += f" --results-dir {results_dir}"
    return cmd


@dataclass
class ReproduceSummary:
    """What one call of :func:`reproduce` did."""

    experiment: str
    """the experiment's name"""
    budget: str
    """the budget it ran under"""
    directory: Path
    """the folder holding the result files"""
    executed: list[str] = field(default_factory=list)
    """run ids executed (and written) by this call"""
    skipped: list[str] = field(default_factory=list)
    """run ids that already had a current result"""
    seconds: float = 0.0
    """wall time of the whole call"""


def reproduce(
    name: str,
    budget: str | None = None,
    results_dir: str | Path = RESULTS_DIR,
    progress: bool = True,
    *,
    run_ids: Iterable[str] | None = None,
) -> ReproduceSummary:
    """Execute every run of experiment ``name`` that has no current result, writing one JSON each.

    ``budget`` defaults to :func:`current_budget`. ``run_ids`` restricts the call to some runs
    (all by default). A run whose file exists with the same spec is skipped; one whose stored
    spec differs is redone and overwritten. Each file is written atomically once its run has
    finished, so an interruption loses at most the run in progress.
    """
    experiment = get_experiment(name)
    budget = resolve_budget(budget)
    results_dir = Path(results_dir)
    runs = runs_of(name, budget)
    if run_ids is not None:
        wanted = list(run_ids)
        unknown = sorted(set(wanted) - {r.run_id for r in runs})
        if unknown:
            raise ValueError(f"run_ids {unknown} are not runs of {name!r} under budget {budget!r}; valid: {[r.run_id for r in runs]}")
        runs = [r for r in runs if r.run_id in set(wanted)]
    summary = ReproduceSummary(name, budget, results_dir / budget / name)
    start = time.perf_counter()
    command = _command(name, budget, results_dir)
    with tqdm(runs, desc=f"{name} ({budget})", unit="run", disable=not progress) as bar:
        for run in bar:
            path = result_path(name, budget, run.run_id, results_dir)
            if _stored_result(path, run) is not None:
                summary.skipped.append(run.run_id)
                continue
            bar.set_postfix_str(run.run_id)
            t0 = time.perf_counter()
            result = experiment.execute(run)
            seconds = time.perf_counter() - t0
            atomic_write_json(path, _record(run, budget, result, seconds, command))
            summary.executed.append(run.run_id)
    summary.seconds = time.perf_counter() - start
    return summary


def _record(run: RunSpec, budget: str, result: dict, seconds: float, command: str) -> dict:
    """A run's result with the provenance every result file carries."""
    reserved = {"spec", "budget", "wall_seconds", "library_version", "command", "environment", "finished_at"}
    clash = reserved & set(result)
    if clash:
        raise ValueError(f"execute() of {run.experiment!r} returned reserved keys {sorted(clash)}")
    return {
        "spec": run.to_dict(),
        "budget": budget,
        "command": command,
        "library_version": cnaplib.__version__,
        "wall_seconds": round(seconds, 3),
        "finished_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "environment": {
            "python": sys.version.split()[0],
            "torch": torch.__version__,
            "numpy": np.__version__,
            "platform": platform.platform(),
        },
        **result,
    }


# --------------------------------------------------------------------------------------------
# Table 4.1: the pretrained executor on ten graph families and three sizes
# --------------------------------------------------------------------------------------------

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
    from .weights import pretrained_info

    try:
        return pretrained_info(name)["sha256"]
    except FileNotFoundError:
        return None


def _load_executor(name: str):
    """The shipped executor ``name`` and its sha256, checked against the weights file itself."""
    from .weights import WEIGHTS_DIR, load_pretrained, pretrained_info

    recorded = pretrained_info(name)["sha256"]
    actual = hashlib.sha256((WEIGHTS_DIR / f"{name}.pt").read_bytes()).hexdigest()
    if actual != recorded:
        raise RuntimeError(f"{name}.pt has sha256 {actual} but {name}.json records {recorded}: retrain or restore it")
    return load_pretrained(name), recorded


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
    from .executor import evaluate_executor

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


EXPERIMENTS["table-4.1"] = Experiment(
    "table-4.1",
    ("table-4.1.1", "table-4.1.2", "table-4.1.3"),
    _table_4_1_runs,
    _table_4_1_execute,
    "the pretrained erdos-renyi-20x5 executor on fresh graphs of 10 families at 20x5, 50x10, 100x20",
)


# Experiments declared in their own modules register themselves on import.
from . import cnap_experiments, maze_experiments, reference_ppo, xlvin_experiments  # noqa: E402,F401
