"""The runner: execute every run of an experiment that has no result yet, one JSON file each.

:func:`reproduce` skips runs with a current result, claims each run it executes (so several
processes can share one sweep, see :mod:`cnaplib.experiments.store`), and writes each result
atomically with its provenance: the spec, the budget, the command, the code that made it
(:func:`cnaplib.experiments.provenance.code_identity`) and the software versions. An interrupted
reproduction leaves only complete files, and a rerun resumes where it stopped.
"""

from __future__ import annotations

import datetime
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

from tqdm import tqdm  # text bars; tqdm.auto warns where ipywidgets is absent

import cnaplib

from .budgets import resolve_budget
from .provenance import code_identity
from .registry import RunSpec, get_experiment, runs_of
from .store import RESULTS_DIR, clean_folder, owner_of, read_result, result_path, try_claim, write_result

RESERVED_KEYS = ("spec", "budget", "wall_seconds", "library_version", "command", "environment", "finished_at", "code")
"""keys every result file carries, which an experiment's own result may not use"""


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
    claimed_elsewhere: dict[str, int | None] = field(default_factory=dict)
    """run ids another live process was executing, with its PID: left to it"""
    seconds: float = 0.0
    """wall time of the whole call"""


def select_runs(name: str, budget: str, run_ids: Iterable[str] | None) -> list[RunSpec]:
    """The runs of ``name`` under ``budget``, restricted to ``run_ids`` (all when None)."""
    runs = runs_of(name, budget)
    if run_ids is None:
        return runs
    wanted = list(run_ids)
    unknown = sorted(set(wanted) - {r.run_id for r in runs})
    if unknown:
        raise ValueError(f"run_ids {unknown} are not runs of {name!r} under budget {budget!r}; valid: {[r.run_id for r in runs]}")
    return [r for r in runs if r.run_id in set(wanted)]


def reproduce(
    name: str,
    budget: str | None = None,
    results_dir: str | Path = RESULTS_DIR,
    progress: bool = True,
    *,
    run_ids: Iterable[str] | None = None,
) -> ReproduceSummary:
    """Execute every run of experiment ``name`` that has no current result, writing one JSON each.

    ``budget`` defaults to :func:`cnaplib.experiments.current_budget`. ``run_ids`` restricts the
    call to some runs (all by default). A run whose file holds a valid result of the same spec is
    skipped; one whose stored spec differs, or whose file is invalid, is redone and overwritten.
    A run another live process has claimed is left to it. Each file is written atomically once
    its run has finished, so an interruption loses at most the runs in progress.
    """
    experiment = get_experiment(name)
    budget = resolve_budget(budget)
    results_dir = Path(results_dir)
    runs = select_runs(name, budget, run_ids)
    summary = ReproduceSummary(name, budget, results_dir / budget / name)
    clean_folder(summary.directory)
    start = time.perf_counter()
    command = _command(name, budget, results_dir)
    with tqdm(runs, desc=f"{name} ({budget})", unit="run", disable=not progress) as bar:
        for run in bar:
            path = result_path(name, budget, run.run_id, results_dir)
            if read_result(path, run) is not None:
                summary.skipped.append(run.run_id)
                continue
            claim = try_claim(path)
            if claim is None:
                summary.claimed_elsewhere[run.run_id] = owner_of(path)
                continue
            try:
                if read_result(path, run, warn=False) is not None:  # finished by another process meanwhile
                    summary.skipped.append(run.run_id)
                    continue
                bar.set_postfix_str(run.run_id)
                t0 = time.perf_counter()
                result = experiment.execute(run)
                write_result(path, make_record(run, budget, result, time.perf_counter() - t0, command))
                summary.executed.append(run.run_id)
            finally:
                claim.release()
    summary.seconds = time.perf_counter() - start
    return summary


def make_record(run: RunSpec, budget: str, result: dict, seconds: float, command: str) -> dict:
    """A run's result with the provenance every result file carries."""
    import numpy as np
    import torch

    clash = set(RESERVED_KEYS) & set(result)
    if clash:
        raise ValueError(f"execute() of {run.experiment!r} returned reserved keys {sorted(clash)}")
    return {
        "spec": run.to_dict(),
        "budget": budget,
        "command": command,
        "library_version": cnaplib.__version__,
        "code": code_identity(),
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
