"""Which code made a table's results, in words: for the report's footnote and the chapters.

Results record their code (:mod:`cnaplib.experiments.provenance`). A report groups the results
it shows by the code that made them, says which group is the current code, names the commit of
each other group, and says what the latest verification at the current code found
(:func:`cnaplib.experiments.verify`). Results written before results recorded their code are
named by the commit that first added their files to the repository.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from .experiments.provenance import code_identity, first_commits
from .experiments.verify import verification_log


UNCOMMITTED = "not in git"
"""what names the commit of an unrecorded result that git has never seen"""


def _commit(code: dict) -> str:
    sha = (code.get("commit") or "no git commit")[:7]
    return sha + (" with uncommitted changes" if code.get("dirty") else "")


def code_summary(results: dict[str, dict], folder: Path) -> dict:
    """Counts of the results made by the current code, by other recorded code, and by unrecorded code.

    ``results``: run id -> stored result; ``folder``: where their files are.
    """
    current = code_identity()["fingerprint"]
    other: Counter = Counter()
    legacy: Counter = Counter()
    n_current = 0
    added = None
    for run_id, result in results.items():
        code = result.get("code")
        if code is None:
            added = first_commits(folder) if added is None else added
            legacy[added.get(f"{run_id}.json", UNCOMMITTED)] += 1
        elif code.get("fingerprint") == current:
            n_current += 1
        else:
            other[_commit(code)] += 1
    return {"n": len(results), "current": n_current, "other": dict(other), "unrecorded": dict(legacy),
            "machines": dict(machine_counts(results))}


def machine_of(result: dict) -> str:
    """The kind of machine that made a result: 'AVX2 (probe acb880ba)' (the vector instructions and
    the first digits of :func:`cnaplib.experiments.hardware.arithmetic_probe`), or 'unrecorded' for
    a result older than that record."""
    env = result.get("environment") or {}
    probe = env.get("arithmetic_probe")
    return "unrecorded" if probe is None else f"{env.get('cpu_capability', '?')} (probe {probe[:8]})"


def machine_counts(results: dict[str, dict]) -> Counter:
    """How many results each kind of machine made (:func:`machine_of`)."""
    return Counter(machine_of(r) for r in results.values())


def describe_machines(machines: dict[str, int]) -> str:
    """'' where one kind of machine made every result, else one clause naming each kind and its count:
    results of one seed made on two kinds do not repeat each other bit for bit (book/appendix_provenance.md)."""
    if len(machines) < 2:
        return ""
    recorded = sorted((k for k in machines if k != "unrecorded"), key=lambda k: -machines[k])
    parts = [f"{machines[k]} on {k}" for k in recorded]
    if "unrecorded" in machines:
        parts.append(f"{machines['unrecorded']} on a machine not recorded")
    return "machines: " + ", ".join(parts)


def latest_verification(name: str, budget: str, results_dir: Path, fingerprint: str | None = None) -> dict | None:
    """What every verification at the current code found: the latest outcome per run, and the
    date of the latest; None where there was none. ``fingerprint``: the current code's, where the
    caller has it already (computing it reads every library file)."""
    current = code_identity()["fingerprint"] if fingerprint is None else fingerprint
    entries = [e for e in verification_log(name, budget, results_dir) if e.get("code", {}).get("fingerprint") == current]
    if not entries:
        return None
    latest = {o.get("run_id"): o for e in entries for o in e.get("outcomes", [])}
    return {"at": entries[-1].get("at", "?"), "outcomes": list(latest.values())}


def describe(summary: dict, verification: dict | None = None, experiment: str | tuple[str, ...] = "") -> str:
    """One line: 'code: all 60 results made by the current code' or what made which."""
    n = summary["n"]
    if n == 0:
        return "code: no results"
    if summary["current"] == n:
        text = f"code: all {n} results made by the current code"
    else:
        parts = []
        if summary["current"]:
            parts.append(f"{summary['current']} by the current code")
        for commit, count in sorted(summary["other"].items()):
            parts.append(f"{count} by earlier code (commit {commit})")
        unrecorded = summary["unrecorded"]
        if unrecorded:
            commits = ", ".join(c if len(unrecorded) == 1 else f"{c} ({k})" for c, k in sorted(unrecorded.items()))
            where = f"files first committed in {commits}" if set(unrecorded) != {UNCOMMITTED} else "files not in git"
            parts.append(f"{sum(unrecorded.values())} by earlier code that was not recorded ({where})")
        text = f"code: of {n} results, " + "; ".join(parts)
    machines = describe_machines(summary.get("machines", {}))
    if machines:  # one seed made on two kinds would not repeat bit for bit: the reader should know
        text += f"; {machines}"
    if verification is not None:
        outcomes = verification.get("outcomes", [])
        same = sum(bool(o.get("identical")) for o in outcomes)
        keys_only = sum(not o.get("identical") and o.get("first_difference") is None for o in outcomes)
        text += f"; verify at the current code ({verification.get('at', '?')[:10]}): {same} of {len(outcomes)} sampled runs identical"
        if keys_only:
            text += f" (of the {len(outcomes) - same} that differ, {keys_only} only in keys the earlier code did not record)"
        elsewhere = sum(not o.get("identical") and o.get("hardware") == "other" for o in outcomes)
        if elsewhere:
            text += f" ({elsewhere} rerun on a machine that rounds otherwise than the stored run's, where bit for bit cannot hold)"
        # a stored run older than the arithmetic record may come from another kind of machine: say so, do not decide
        unknown = sum(not o.get("identical") and o.get("first_difference") is not None and o.get("hardware") == "unrecorded"
                      for o in outcomes)
        if unknown:
            text += (f" ({unknown} {'differs' if unknown == 1 else 'differ'} from a stored run that did not record its machine's arithmetic: "
                     "another kind of machine can explain that)")
    elif summary["current"] < n and experiment:
        names = [experiment] if isinstance(experiment, str) else list(experiment)
        commands = " and ".join(f"`python -m cnaplib verify {name}`" for name in names)
        text += f"; {commands} {'reruns' if len(names) == 1 else 'rerun'} a sample at the current code"
    return text
