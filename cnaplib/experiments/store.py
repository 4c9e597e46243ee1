"""The results store: one JSON file per finished run, written atomically, read back with checks.

A result lives at ``results_dir/<budget>/<experiment>/<run_id>.json``. A run being executed is
*claimed* by ``<run_id>.lock``, a file holding its owner's PID under an exclusive ``flock``: any
number of processes can share one sweep, none repeats a run another is executing, and the lock of
a process that died is released by the kernel, so the next claimant takes it over.

Reading is checked: a file that is not UTF-8 JSON, not an object, or lacks a key the report reads
(:attr:`Experiment.result_keys`) is invalid. It is named in a warning, counts as missing (a
rerun redoes it) and is never tabulated. A file whose stored spec differs from the current
declaration is stale and counts as missing too, silently: that is what a changed declaration
means.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import warnings
from pathlib import Path

import cnaplib

from ..io import atomic_write_json, clean_orphans
from .budgets import check_budget, resolve_budget
from .registry import Experiment, RunSpec, get_experiment, runs_of

RESULTS_DIR = Path(cnaplib.__file__).resolve().parent.parent / "results"
"""the project's results store"""


class InvalidResultWarning(UserWarning):
    """A stored result file that cannot be a result: it is ignored and will be redone."""


def result_path(name: str, budget: str, run_id: str, results_dir: str | Path = RESULTS_DIR) -> Path:
    """Where the result of one run lives: ``results_dir/<budget>/<experiment>/<run_id>.json``."""
    return Path(results_dir) / check_budget(budget) / name / f"{run_id}.json"


def _has_key(result: dict, dotted: str) -> bool:
    node = result
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def invalid_reason(result, experiment: Experiment) -> str | None:
    """Why ``result`` (parsed JSON) cannot be a result of ``experiment``, or None if it can."""
    if not isinstance(result, dict):
        return f"a JSON {type(result).__name__}, not an object"
    if not isinstance(result.get("spec"), dict):
        return "no 'spec' object"
    missing = [key for key in experiment.result_keys if not _has_key(result, key)]
    return f"missing keys {missing}" if missing else None


def read_result(path: Path, run: RunSpec, *, warn: bool = True) -> dict | None:
    """The result at ``path`` if it exists, is valid and was made by ``run``'s exact spec.

    An invalid file is named in an :class:`InvalidResultWarning` (unless ``warn`` is false).
    """
    try:
        result = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, ValueError) as err:
        if warn:
            warnings.warn(f"ignoring invalid result file {path}: {type(err).__name__}: {err}", InvalidResultWarning, stacklevel=2)
        return None
    reason = invalid_reason(result, get_experiment(run.experiment))
    if reason is not None:
        if warn:
            warnings.warn(f"ignoring invalid result file {path}: {reason}", InvalidResultWarning, stacklevel=2)
        return None
    return result if result["spec"] == run.to_dict() else None


def load_results(name: str, budget: str | None = None, results_dir: str | Path = RESULTS_DIR) -> dict[str, dict]:
    """The stored results of experiment ``name`` under ``budget``, by run id.

    Only valid results whose stored spec equals the current declaration count: a result made
    under other parameters is stale and left out, never reported as if it were current.
    """
    budget = resolve_budget(budget)
    out = {}
    for run in runs_of(name, budget):
        result = read_result(result_path(name, budget, run.run_id, results_dir), run)
        if result is not None:
            out[run.run_id] = result
    return out


def write_result(path: Path, record: dict) -> None:
    """Write one result atomically (and durably: the folder is synced after the rename)."""
    atomic_write_json(path, record)


class Claim:
    """An exclusive claim on one run, held by this process until :meth:`release`."""

    def __init__(self, path: Path, fd: int):
        self.path, self._fd = path, fd

    def release(self) -> None:
        """Remove the lock file, then drop the lock (in this order: a waiting claimant that opened
        the old file re-checks for the result, which is written before the release)."""
        if self._fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None


def lock_path(result: Path) -> Path:
    """The lock file that claims the run whose result goes to ``result``."""
    return result.with_suffix(".lock")


def try_claim(result: Path) -> Claim | None:
    """Claim the run whose result goes to ``result``, or None if a live process holds it.

    The lock file records the owner's PID for people (``owner_of``); the lock itself is the
    ``flock``, which dies with its process.
    """
    path = lock_path(result)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        if err.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            return None
        raise
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return Claim(path, fd)


def owner_of(result: Path) -> int | None:
    """The PID recorded in the run's lock file, if there is one."""
    try:
        return int(lock_path(result).read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def clean_folder(folder: Path) -> list[Path]:
    """Remove what interrupted writers left in ``folder``: temporary files of dead processes."""
    return clean_orphans(folder)
