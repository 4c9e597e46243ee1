"""Verification: rerun stored runs at the current code and compare them bit for bit.

A result file claims that its code, with its spec, gives its numbers. :func:`verify` tests the
claim for the current code: it reruns a random sample of an experiment's stored runs in a
temporary folder and compares each fresh result with the stored one, key by key, ignoring only
what cannot repeat (wall times, the finishing time, the provenance block), and says whether the
rerun's machine rounds as the stored run's did (bit for bit holds only there). Every outcome is also
appended to ``<experiment folder>/_verify-log.json``, which the report reads to say whether the
current code still gives the stored numbers.
"""

from __future__ import annotations

import datetime
import fnmatch
import math
import random
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..io import atomic_write_json, read_json
from .budgets import resolve_budget
from .hardware import same_arithmetic
from .provenance import code_identity
from .runner import RESERVED_KEYS, reproduce
from .store import RESULTS_DIR, load_results, result_path

IGNORED = frozenset(RESERVED_KEYS) - {"spec", "budget"}
"""top-level keys left out of the comparison: times, command, versions, code"""
LOG_NAME = "_verify-log.json"
"""the verification log beside an experiment's results (run ids cannot start with '_')"""


def is_timing(key: str) -> bool:
    """Keys that hold measured durations, which no rerun repeats: '*seconds*', '*_time_s'."""
    return "seconds" in key or key.endswith("_time_s")


def comparable(result, _top: bool = True):
    """``result`` without what verification ignores (the provenance keys at the top, measured
    durations at every level): two results that reproduce each other give equal ``comparable``
    (after ``json.dumps``, where NaN equals NaN)."""
    if isinstance(result, dict):
        return {k: comparable(v, False) for k, v in result.items() if not (_top and k in IGNORED) and not is_timing(k)}
    if isinstance(result, list):
        return [comparable(v, False) for v in result]
    return result


def key_changes(stored, fresh, path: str = "") -> list[str]:
    """Key paths present on one side only, e.g. ``'+compiled_planning'`` (only in the rerun) or
    ``'-train.losses'`` (only stored): a result written by code that recorded other things."""
    if not (isinstance(stored, dict) and isinstance(fresh, dict)):
        return []
    out = []
    for key in sorted(set(stored) | set(fresh)):
        if (not path and key in IGNORED) or is_timing(key):
            continue
        where = f"{path}.{key}" if path else key
        if key not in stored:
            out.append(f"+{where}")
        elif key not in fresh:
            out.append(f"-{where}")
        else:
            out += key_changes(stored[key], fresh[key], where)
    return out


def first_difference(stored, fresh, path: str = "") -> str | None:
    """The first key path whose values differ in ``stored`` and ``fresh`` (keys both hold), or None.

    Floats compare bit for bit (NaN equals NaN: the same computation gives the same NaN). Keys
    that only one side holds are :func:`key_changes`, not values that differ.
    """
    if isinstance(stored, dict) and isinstance(fresh, dict):
        for key in sorted(set(stored) & set(fresh)):
            if (not path and key in IGNORED) or is_timing(key):
                continue
            found = first_difference(stored[key], fresh[key], f"{path}.{key}" if path else key)
            if found:
                return found
        return None
    if isinstance(stored, list) and isinstance(fresh, list):
        if len(stored) != len(fresh):
            return f"{path} (length {len(stored)} vs {len(fresh)})"
        for i, (a, b) in enumerate(zip(stored, fresh)):
            found = first_difference(a, b, f"{path}[{i}]")
            if found:
                return found
        return None
    if isinstance(stored, float) and isinstance(fresh, float) and math.isnan(stored) and math.isnan(fresh):
        return None
    if type(stored) is not type(fresh) or stored != fresh:
        return path or "(the whole result)"
    return None


@dataclass
class VerifyOutcome:
    """One rerun run and how it compared."""

    run_id: str
    identical: bool
    """every value bit for bit the same, and the same keys"""
    first_difference: str | None
    """key path of the first value that differs, e.g. 'train.eval_means[3]' (None: none does)"""
    stored_value: object
    fresh_value: object
    stored_code: dict | None
    """the stored result's ``code`` block (None: written before results recorded their code)"""
    seconds: float
    key_changes: list[str]
    """keys only the rerun holds ('+key') or only the stored result holds ('-key')"""
    hardware: str = "unrecorded"
    """'same' or 'other' arithmetic of the rerun's machine against the stored run's (their
    ``environment.arithmetic_probe``, :mod:`cnaplib.experiments.hardware`); 'unrecorded' where the
    stored run did not record it. On 'other' hardware bit for bit is not to be expected."""
    moved: dict = field(default_factory=dict)
    """the result's top-level numbers that the rerun changed, ``{key: [stored, rerun]}`` (e.g.
    ``{'final': [609.8, 640.1]}``): how far a differing rerun moved the headline, kept in the log"""


def _value_at(result, where: str | None):
    """The value at a key path like 'train.eval_means[3]' (None where it is not there)."""
    if where is None:
        return None
    node = result
    for part in where.split(" (")[0].replace("[", ".").replace("]", "").split("."):
        try:
            node = node[int(part)] if isinstance(node, list) else node[part]
        except (KeyError, IndexError, ValueError, TypeError):
            return None
    return node if isinstance(node, (int, float, str, bool)) or node is None else type(node).__name__


def is_number(value) -> bool:
    """An int or float of a result, not a flag (``True`` is an int to Python)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def moved_numbers(stored: dict, fresh: dict) -> dict:
    """The top-level numbers (not times) both results hold that differ: ``{key: [stored, fresh]}``."""
    a, b = comparable(stored), comparable(fresh)
    return {k: [a[k], b[k]] for k in sorted(set(a) & set(b))
            if is_number(a[k]) and is_number(b[k]) and first_difference(a[k], b[k]) is not None}


def _identical(where: str | None, changes: list[str]) -> bool:
    """Bit for bit the same: no value differs (``where``, :func:`first_difference`) and no key is on
    one side only (``changes``, :func:`key_changes`)."""
    return where is None and not changes


def choose_runs(stored: list[str], sample: int, pattern: str | None = None, seed: int | None = None) -> list[str]:
    """``sample`` of the ``stored`` run ids (those matching ``pattern``), chosen at random."""
    pool = sorted(r for r in stored if pattern is None or fnmatch.fnmatchcase(r, pattern))
    return sorted(random.Random(seed).sample(pool, min(sample, len(pool))))


def verify(
    name: str,
    sample: int = 2,
    budget: str | None = None,
    results_dir: str | Path = RESULTS_DIR,
    *,
    runs: str | None = None,
    seed: int | None = None,
    progress: bool = True,
    log: bool = True,
) -> list[VerifyOutcome]:
    """Rerun ``sample`` stored runs of ``name`` (matching glob ``runs``) and compare them bit for bit.

    Raises ValueError where no stored run qualifies. With ``log``, appends the outcomes to the
    experiment's verification log.
    """
    budget = resolve_budget(budget)
    if isinstance(sample, bool) or not isinstance(sample, int) or sample < 1:
        raise ValueError(f"sample must be a positive integer, got {sample!r}")
    stored = load_results(name, budget, results_dir)
    chosen = choose_runs(list(stored), sample, runs, seed)
    if not chosen:
        what = f" matching {runs!r}" if runs else ""
        raise ValueError(f"experiment {name!r} has no stored {budget} results{what} in {results_dir} to verify")
    outcomes = []
    for run_id in chosen:
        with tempfile.TemporaryDirectory(prefix="cnaplib-verify-") as tmp:
            summary = reproduce(name, budget, tmp, progress=progress, run_ids=[run_id])
            fresh = read_json(result_path(name, budget, run_id, tmp))
        where = first_difference(stored[run_id], fresh)
        changes = key_changes(stored[run_id], fresh)
        outcomes.append(VerifyOutcome(
            run_id, _identical(where, changes), where, _value_at(stored[run_id], where), _value_at(fresh, where),
            stored[run_id].get("code"), round(summary.seconds, 3), changes,
            same_arithmetic(stored[run_id].get("environment"), fresh.get("environment")),
            moved_numbers(stored[run_id], fresh),
        ))
    if log:
        _append_log(Path(results_dir) / budget / name, outcomes)
    return outcomes


RUN_COLUMNS = ["experiment", "run_id", "identical", "first_difference", "hardware"]
"""the columns of :func:`compare_stored_runs`"""


def compare_stored_runs(other_dir: str | Path, budget: str = "full", results_dir: str | Path = RESULTS_DIR,
                        names=None):
    """Every run that both stores hold, compared bit for bit as :func:`verify` compares a rerun.

    For two stores of the same runs made on machines of other arithmetic (``hardware`` 'other'),
    this counts the runs that came out the same all the same. ``names``: the experiments to look
    at (default: every registered one). A DataFrame of :data:`RUN_COLUMNS`, one line per run.
    """
    import pandas as pd

    from .registry import EXPERIMENTS

    budget = resolve_budget(budget)
    lines = []
    for name in EXPERIMENTS if names is None else names:
        mine, theirs = load_results(name, budget, results_dir), load_results(name, budget, other_dir)
        for run_id in (r for r in mine if r in theirs):
            where = first_difference(mine[run_id], theirs[run_id])
            lines.append((name, run_id, _identical(where, key_changes(mine[run_id], theirs[run_id])), where,
                          same_arithmetic(mine[run_id].get("environment"), theirs[run_id].get("environment"))))
    return pd.DataFrame(lines, columns=RUN_COLUMNS)


def _append_log(folder: Path, outcomes: list[VerifyOutcome]) -> None:
    path = folder / LOG_NAME
    try:
        entries = read_json(path)
        entries = entries if isinstance(entries, list) else []
    except (OSError, ValueError):
        entries = []
    entries.append({
        "at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "code": code_identity(),
        "outcomes": [{k: v for k, v in asdict(o).items() if k not in ("stored_value", "fresh_value")} for o in outcomes],
    })
    atomic_write_json(path, entries)


def verification_log(name: str, budget: str, results_dir: str | Path = RESULTS_DIR) -> list[dict]:
    """The entries of an experiment's verification log, oldest first (empty if none)."""
    try:
        entries = read_json(Path(results_dir) / budget / name / LOG_NAME)
    except (OSError, ValueError):
        return []
    return entries if isinstance(entries, list) else []
