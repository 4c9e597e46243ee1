"""The runner: execute every run of an experiment that has no result yet, one JSON file each.

:func:`reproduce` skips runs with a current result, claims each run it executes (so several
processes can share one sweep, see :mod:`cnaplib.experiments.store`), and writes each result
atomically with its provenance: the spec, the budget, the command, the code that made it
(:func:`cnaplib.experiments.provenance.code_identity`) and the software versions. An interrupted
reproduction leaves only complete files, and a rerun resumes where it stopped. The runs execute in
this process, in local worker processes or on a Ray cluster (:mod:`cnaplib.experiments.backends`);
skipping, claiming and writing happen here, in this process, whichever executes them.
"""

from __future__ import annotations

import datetime
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from tqdm import tqdm  # text bars; tqdm.auto warns where ipywidgets is absent

import cnaplib

from ..devices import DEVICE_ENV, check_device, device_environment
from .backends import check_jobs, check_ray_address, make_backend, run_environment
from .budgets import resolve_budget
from .provenance import code_identity
from .registry import RunSpec, get_experiment, runs_of
from .store import RESULTS_DIR, Claim, clean_folder, owner_of, read_result, result_path, try_claim, write_result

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
    backend: str = "serial"
    """where the runs executed (:attr:`cnaplib.experiments.backends.Backend.description`)"""
    startup_seconds: float = 0.0
    """of :attr:`seconds`, the time until the backend could take runs (starting or reaching a Ray cluster)"""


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
    jobs: int | None = None,
    ray: str | None = None,
    device: str | None = None,
) -> ReproduceSummary:
    """Execute every run of experiment ``name`` that has no current result, writing one JSON each.

    ``budget`` defaults to :func:`cnaplib.experiments.current_budget`. ``run_ids`` restricts the
    call to some runs (all by default). A run whose file holds a valid result of the same spec is
    skipped; one whose stored spec differs, or whose file is invalid, is redone and overwritten.
    A run another live process has claimed is left to it. Each file is written atomically once
    its run has finished, so an interruption loses at most the runs in progress.

    Where the runs execute (:mod:`cnaplib.experiments.backends`): in this process, one at a time
    (the default); with ``jobs`` N > 1, in N local worker processes; with ``ray`` ('local', 'auto'
    or a cluster's address), as Ray tasks, ``jobs`` (default: the cluster's CPUs) at a time.
    Whatever the backend, this process claims each run just before it is submitted, writes its
    result when it comes back and releases the claim; on an error or an interruption it cancels
    the runs in flight, releases every claim and re-raises. ``device`` ('cpu', 'cuda' or 'auto';
    default ``CNAP_DEVICE``, else 'cpu') is the device every run uses, set as ``CNAP_DEVICE`` for
    the workers and recorded in each result's ``environment``.
    """
    get_experiment(name)  # an unknown name is refused first, with the valid ones
    budget = resolve_budget(budget)
    check_jobs(jobs)
    check_ray_address(ray)
    device = check_device(os.environ.get(DEVICE_ENV, "cpu") if device is None else device,
                          "device" if device is not None else f"environment variable {DEVICE_ENV}")
    results_dir = Path(results_dir)
    runs = select_runs(name, budget, run_ids)
    summary = ReproduceSummary(name, budget, results_dir / budget / name)
    clean_folder(summary.directory)
    start = time.perf_counter()
    command = _command(name, budget, results_dir)
    code = code_identity()  # before any worker starts: every result must come from this code
    claims: dict[str, Claim] = {}  # the runs this call has claimed and not yet written

    with tqdm(total=len(runs), desc=f"{name} ({budget})", unit="run", disable=not progress) as bar:

        def show(done: int = 1) -> None:
            bar.set_postfix_str(", ".join(claims), refresh=False)
            bar.update(done)

        def to_execute() -> Iterator[RunSpec]:
            """The runs to execute, each claimed as the backend takes it; the others counted."""
            for run in runs:
                path = result_path(name, budget, run.run_id, results_dir)
                if read_result(path, run) is not None:
                    summary.skipped.append(run.run_id)
                    show()
                    continue
                claim = try_claim(path)
                if claim is None:
                    summary.claimed_elsewhere[run.run_id] = owner_of(path)
                    show()
                    continue
                if read_result(path, run, warn=False) is not None:  # finished by another process meanwhile
                    claim.release()
                    summary.skipped.append(run.run_id)
                    show()
                    continue
                claims[run.run_id] = claim
                show(0)
                yield run

        try:
            with make_backend(jobs, ray, device) as backend, device_environment(backend.device):
                summary.backend, summary.startup_seconds = backend.description, time.perf_counter() - start
                if backend.local:  # long runs checkpoint beside their result and resume from it
                    backend.checkpoint_dir = summary.directory
                for done in backend.execute(to_execute()):
                    run = done.run
                    if done.fingerprint is not None and done.fingerprint != code["fingerprint"]:
                        raise RuntimeError(
                            f"run {run.run_id} was executed by other code than this process's: library fingerprint "
                            f"{done.fingerprint[:12]}... there, {code['fingerprint'][:12]}... here. Its result is not "
                            f"written; workers must run this cnaplib (changed since the call started?)")
                    path = result_path(name, budget, run.run_id, results_dir)
                    write_result(path, make_record(run, budget, done.result, done.seconds, command, done.environment))
                    claims.pop(run.run_id).release()
                    summary.executed.append(run.run_id)
                    show()
        finally:
            for claim in claims.values():  # runs in flight when it stopped: free for the next process
                claim.release()
            claims.clear()
    order = {run.run_id: i for i, run in enumerate(runs)}
    summary.executed.sort(key=order.__getitem__)  # workers finish in any order; report the declared one
    summary.seconds = time.perf_counter() - start
    return summary


def make_record(run: RunSpec, budget: str, result: dict, seconds: float, command: str, environment: dict | None = None) -> dict:
    """A run's result with the provenance every result file carries.

    ``environment`` is where the run ran (:func:`~cnaplib.experiments.backends.run_environment`
    of its worker; default: this process's).
    """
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
        "environment": run_environment() if environment is None else environment,
        **result,
    }
