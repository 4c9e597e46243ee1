"""More seeds where five leave a verdict open and a run is cheap (a labelled extra, issue 13).

With five seeds a difference of means has a wide bootstrap interval, and some of chapter 4's
claims come out *inconclusive* only for that (:mod:`cnaplib.verdicts`). Where such a claim's runs
take under a minute each on one core, this experiment runs ten more seeds (5-14) of exactly the
same specs; the report tables ``<table>-more-seeds`` show the cell over all fifteen, and
``report verdicts`` lists their claims a second time, under the protocol ``... extra seeds``,
beside the five-seed line (which stays the headline: it is the dissertation's count).

The cells (:data:`CELLS`) were chosen from the five-seed verdicts at full budget, before any
extra seed ran:

* Table 4.2.1, Acrobot, PPO and XLVIN-R: "XLVIN-R > PPO" under ``final`` was inconclusive
  (+72.5, interval [0.0, 217.5]); the runs take about 25 s and 55 s.
* table-4.2.1-as-coded, CartPole, all three agents: both "XLVIN > PPO" claims under
  ``best-during-training`` were inconclusive (intervals about [-70, 60]); runs of 35-50 s.

XLVIN-B on Acrobot (105 s a run) and the as-coded Acrobot runs (7 minutes) are not cheap, and
their open claims wait for the full sweeps.
"""

from __future__ import annotations

from .registry import Experiment, RunSpec, get_experiment
from .table_4_2_1 import seed_run_id

EXTRA_SEEDS = {"quick": (1,), "full": tuple(range(5, 15))}
"""the seeds added to the source experiment's own (quick: 0, full: 0-4)"""

CELLS = (
    ("table-4.2.1", ("ppo", "xlvin-r"), ("Acrobot-v1",)),
    ("table-4.2.1-as-coded", ("ppo", "xlvin-r", "xlvin-b"), ("CartPole-v1",)),
)
"""(source experiment, its rows, its columns) whose cells get :data:`EXTRA_SEEDS`; each source's
report table of the same name gets a ``<source>-more-seeds`` twin"""


def _source_runs(source: str, budget: str, seeds: tuple[int, ...]) -> list[RunSpec]:
    """The source experiment's own run builder, at other seeds."""
    if source == "table-4.2.1":
        from .table_4_2_1 import _runs

        return _runs(budget, seeds)
    if source == "table-4.2.1-as-coded":
        from .as_coded import runs_4_2_1

        return runs_4_2_1(budget, seeds)
    raise ValueError(f"source must be one of {[c[0] for c in CELLS]}, got {source!r}")


def run_id(source: str, row: str, column: str, seed: int) -> str:
    """'table-4.2.1-xlvin-r-Acrobot-v1-seed5': the source's run id, prefixed with the source (two
    sources may share a cell's id)."""
    return _prefixed(source, seed_run_id(row, column, seed))


def _prefixed(source: str, source_run_id: str) -> str:
    return f"{source}-{source_run_id}"


def _runs(budget: str) -> list[RunSpec]:
    runs = []
    for source, rows, columns in CELLS:
        wanted = {seed_run_id(row, column, seed) for row in rows for column in columns for seed in EXTRA_SEEDS[budget]}
        for spec in _source_runs(source, budget, EXTRA_SEEDS[budget]):
            if spec.run_id in wanted:
                runs.append(RunSpec("more-seeds", _prefixed(source, spec.run_id), {**spec.params, "source": source}))
    return runs


def _execute(run: RunSpec) -> dict:
    """The source experiment's own execution of the same parameters."""
    params = dict(run.params)
    source = params.pop("source")
    return get_experiment(source).execute(RunSpec(source, run.run_id[len(_prefixed(source, "")):], params))


EXPERIMENT = Experiment(
    "more-seeds",
    tuple(f"{source}-more-seeds" for source, _, _ in CELLS),
    _runs,
    _execute,
    "ten more seeds of the cheap runs whose five-seed verdicts stay open",
    result_keys=get_experiment("table-4.2.1").result_keys,
)
