"""Tables of our results beside the dissertation's published numbers.

A table is declared (:class:`TableSpec`) by the experiment whose results feed it, its rows,
columns and metrics, which runs make each cell, and how a cell's runs reduce to per-item values
(one value per test graph, per seed, ...). :func:`table` builds the long-format DataFrame

    row, column, metric, ours_mean, ours_std, n, paper_mean, paper_std, budget

with one line per cell; :func:`format_table` renders it for people. Our numbers come only from
result files written by :func:`cnaplib.experiments.reproduce`; a cell with no result has NaN and
``n = 0``, never a made-up value. The paper columns come from :mod:`cnaplib.paper`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from .code_report import code_summary, describe, latest_verification
from .experiments import EXPERIMENTS, RESULTS_DIR, check_budget, get_experiment, load_results, result_path, runs_of, source_fingerprint
from .checkpoints import CHECKPOINT_SUFFIX
from .experiments.store import owner_of
from .experiments.verify import is_number
from .io import pid_alive
from .paper import DISPLAY_NAMES, PAPER
from .paper import TABLES as PAPER_TABLES

COLUMNS = ["row", "column", "metric", "ours_mean", "ours_std", "n", "paper_mean", "paper_std", "budget"]

METRIC_LABELS = {
    "mse": "MSE",
    "accuracy": "Accuracy %",
    "reward-greedy-accuracy": "r-greedy acc. %",
    "best-during-training": "best during training",
    "final": "final",
}
"""printed name of each metric"""

METRIC_NOTES = {
    "reward-greedy-accuracy": "accuracy of argmax_a r(s, a), a policy that plans nothing (our baseline)",
    "final": "the final policy on {episodes} fresh test episodes, chosen without looking at them",
}
"""what an extra metric of ours means, printed under the table ({episodes}: what the runs used)"""

_DECIMALS = {"mse": 2, "accuracy": 1, "reward-greedy-accuracy": 1, "best-during-training": 1, "final": 1}


@dataclass(frozen=True)
class TableSpec:
    """How one report table is made from one experiment's results."""

    name: str
    """its id, e.g. 'table-4.1.1' (the dissertation's numbering)"""
    experiment: str | tuple[str, ...]
    """the experiment (cnaplib.experiments.EXPERIMENTS) whose results feed it, or several (their
    run ids must differ)"""
    rows: tuple[str, ...]
    """row keys, in printed order"""
    columns: tuple[str, ...]
    """column keys, in printed order"""
    metrics: tuple[str, ...]
    """metrics per column: the dissertation's, then any of ours"""
    cell_runs: Callable[[str, str, str], list[str]]
    """(row, column, budget) -> the run ids whose results make that cell"""
    values: Callable[[list[dict], str], np.ndarray]
    """(results of a cell's runs, metric) -> one value per item; mean and std are taken over them"""
    items: str = "test graphs"
    """what n counts, for the printed table"""
    decimals: int | None = None
    """decimals of our numbers, if not the metric's default (Table 4.3's rewards lie near 0)"""
    added_rows: tuple[str, ...] = ()
    """rows of ours added after the table was first reproduced (baselines beside the dissertation's,
    e.g. 'ppo-separate'): shown, with n = 0 until their runs land, but not needed for the table to
    count as reproduced at a budget (:func:`available_budget`)"""
    extends: str | None = None
    """the table whose cells this one extends with more seeds (``<table>-more-seeds``): the same
    runs and then more, so its claims are that table's, listed again as an extra"""
    partial_cells: bool = False
    """show a cell with whichever of its runs have finished, marked with their count, while a sweep
    lands over several sessions (Table 4.4); :func:`cell_values`, and so :func:`intervals` and the
    verdicts that read it, still take only cells with all their runs"""

    @property
    def experiments(self) -> tuple[str, ...]:
        return (self.experiment,) if isinstance(self.experiment, str) else tuple(self.experiment)


def _family_size_run(row: str, column: str, budget: str) -> list[str]:
    """Table 4.1.x: the cell (family, 'SxA') is the single run '<family>-<SxA>'."""
    return [f"{row}-{column}"]


def _per_graph(results: list[dict], metric: str) -> np.ndarray:
    """Table 4.1.x: the per-graph values of ``metric``, over all the cell's runs."""
    return np.concatenate([np.asarray(r["per_graph"][metric], dtype=float) for r in results])


def _table_4_1(name: str) -> TableSpec:
    paper = PAPER_TABLES[name]
    return TableSpec(
        name, "table-4.1", paper.rows, paper.columns, (*paper.metrics, "reward-greedy-accuracy"), _family_size_run, _per_graph
    )


def _seed_runs(row: str, column: str, budget: str) -> list[str]:
    """Tables 4.2.1 and ppo-reference: the cell (agent, environment) is one run per seed of the budget."""
    from .experiments.table_4_2_1 import SEEDS, seed_run_id

    return [seed_run_id(row, column, seed) for seed in SEEDS[budget]]


def _per_seed(results: list[dict], metric: str) -> np.ndarray:
    """Table 4.2.1: one value of ``metric`` (a mean episodic reward) per seed."""
    return np.array([r[metric] for r in results], dtype=float)


TABLES: dict[str, TableSpec] = {name: _table_4_1(name) for name in ("table-4.1.1", "table-4.1.2", "table-4.1.3")}
TABLES["table-4.2.1"] = TableSpec(
    "table-4.2.1",
    "table-4.2.1",
    (*PAPER_TABLES["table-4.2.1"].rows, "ppo-separate", "xlvin-r-separate", "xlvin-b-separate"),  # ours: no paper numbers
    (*PAPER_TABLES["table-4.2.1"].columns, "CartPole-v1-500"),
    ("best-during-training", "final"),
    _seed_runs,
    _per_seed,
    items="seeds",
    added_rows=("ppo-separate", "xlvin-r-separate", "xlvin-b-separate"),
)
TABLES["ppo-reference"] = TableSpec(
    "ppo-reference",
    "ppo-reference",
    ("cnaplib", "stable-baselines3", "stable-baselines3-defaults", "ppo-separate"),
    (*TABLES["table-4.2.1"].columns, "MountainCarContinuous-v0 (10 bins)"),
    ("final",),
    _seed_runs,
    _per_seed,
    items="seeds",
    added_rows=("stable-baselines3-defaults", "ppo-separate"),
)


def _setting(column: str) -> dict[str, int]:
    """Tables 4.3.x: a column key -> the setting it varies ('5 bins' -> n_bins 5, '2 steps' -> depth 2)."""
    from .experiments.table_4_3 import MAIN_BINS, MAIN_DEPTH

    if column.endswith(("bins",)):
        return {"bins": int(column.split()[0]), "depth": MAIN_DEPTH}
    if column.endswith(("step", "steps")):
        return {"bins": MAIN_BINS, "depth": int(column.split()[0])}
    return {"bins": MAIN_BINS, "depth": MAIN_DEPTH}  # Table 4.3.1's single column


def _cnap_runs(row: str, column: str, budget: str) -> list[str]:
    """Tables 4.3.x: the cell (agent, setting) is one run per seed of the budget."""
    from .experiments.table_4_3 import SEEDS, run_id

    setting = _setting(column)
    return [run_id(row, setting["bins"], setting["depth"], seed) for seed in SEEDS[budget]]


_SEPARATE_ROWS = {"table-4.3.1": ("ppo-separate", "cnap-r-separate"), "table-4.3.2": ("ppo-separate",)}
"""Tables 4.3.x's rows beyond the dissertation's (no paper numbers): where their runs exist"""

for _name in ("table-4.3.1", "table-4.3.2", "table-4.3.3"):
    TABLES[_name] = TableSpec(
        _name, "table-4.3", (*PAPER_TABLES[_name].rows, *_SEPARATE_ROWS.get(_name, ())), PAPER_TABLES[_name].columns,
        ("best-during-training", "final"), _cnap_runs, _per_seed, items="seeds", decimals=2,
        added_rows=_SEPARATE_ROWS.get(_name, ()),
    )


def _mujoco_runs(row: str, column: str, budget: str) -> list[str]:
    """Table 4.4: the cell (agent or sampler, environment) is one run per seed, where its figure has that row."""
    from .experiments.mujoco import FIGURES, ROWS, SEEDS, run_id

    figure = next(name for name, envs in FIGURES.items() if column in envs)
    rows = ROWS[figure] if row in ROWS[figure] else ()
    return [run_id(row, column, seed) for seed in SEEDS[budget]] if rows else [f"{row}-not-in-{figure}"]


def _table_4_4() -> TableSpec:
    from .experiments.mujoco import FIGURES, ROWS

    rows = tuple(dict.fromkeys(row for name in FIGURES for row in ROWS[name]))
    columns = tuple(env for envs in FIGURES.values() for env in envs)
    return TableSpec("table-4.4", tuple(FIGURES), rows, columns, ("final", "best-during-training"), _mujoco_runs,
                     _per_seed, items="seeds", decimals=1, partial_cells=True)


TABLES["table-4.4"] = _table_4_4()
"""every report table, by name"""


def _ablation_runs(row: str, column: str, budget: str) -> list[str]:
    """The executor ablation: the cell (agent, environment) is one run per seed of the budget."""
    from .experiments.executor_ablation import SEEDS, run_id

    return [run_id(row, column, seed) for seed in SEEDS[budget]]


def _executor_ablation() -> TableSpec:
    from .experiments.executor_ablation import AGENT_NAMES, COLUMNS

    return TableSpec("executor-ablation", "executor-ablation", AGENT_NAMES, tuple(COLUMNS), ("final", "best-during-training"),
                     _ablation_runs, _per_seed, items="seeds", decimals=1)


TABLES["executor-ablation"] = _executor_ablation()


def _as_coded_4_2_1_runs(row: str, column: str, budget: str) -> list[str]:
    """table-4.2.1-as-coded: the cell (agent, environment) is one run per seed of the budget."""
    from .experiments.as_coded import SEEDS
    from .experiments.table_4_2_1 import seed_run_id

    return [seed_run_id(row, column, seed) for seed in SEEDS[budget]]


def _as_coded_4_3_1_runs(row: str, column: str, budget: str) -> list[str]:
    """table-4.3.1-as-coded: the cell (agent, '10 bins') is one run per seed of the budget."""
    from .experiments.as_coded import SEEDS, run_id_4_3_1

    return [run_id_4_3_1(row, seed) for seed in SEEDS[budget]]


def _as_coded_ablation_runs(row: str, column: str, budget: str) -> list[str]:
    """as-coded-ablation: the cell (variant, agent) is one run per seed, where the variant applies to the agent."""
    from .experiments.as_coded import SEEDS, VARIANTS, ablation_run_id

    if column not in VARIANTS[row][2]:
        return [f"{column}-{row}-not-applicable"]
    return [ablation_run_id(row, column, seed) for seed in SEEDS[budget]]


def _as_coded_tables() -> dict[str, TableSpec]:
    from .experiments.as_coded import ABLATION_AGENTS, COLUMN_4_3_1, COLUMNS_4_2_1, ROWS_4_2_1, ROWS_4_3_1, VARIANTS

    metrics = ("best-during-training", "final")
    return {
        "table-4.2.1-as-coded": TableSpec("table-4.2.1-as-coded", "table-4.2.1-as-coded", ROWS_4_2_1, tuple(COLUMNS_4_2_1),
                                          metrics, _as_coded_4_2_1_runs, _per_seed, items="seeds"),
        "table-4.3.1-as-coded": TableSpec("table-4.3.1-as-coded", "table-4.3.1-as-coded", ROWS_4_3_1, (COLUMN_4_3_1,),
                                          metrics, _as_coded_4_3_1_runs, _per_seed, items="seeds", decimals=2),
        "as-coded-ablation": TableSpec("as-coded-ablation", "as-coded-ablation", tuple(VARIANTS), ABLATION_AGENTS,
                                       metrics, _as_coded_ablation_runs, _per_seed, items="seeds"),
    }


TABLES.update(_as_coded_tables())


def _more_seeds_tables() -> dict[str, TableSpec]:
    """``<source>-more-seeds``: a source table's cells of :data:`cnaplib.experiments.more_seeds.CELLS`,
    over the source's seeds and then the extra ones."""
    from .experiments.more_seeds import CELLS, EXTRA_SEEDS, run_id

    out = {}
    for source, rows, columns in CELLS:
        base = TABLES[source]

        def cell_runs(row, column, budget, base=base, source=source):
            return [*base.cell_runs(row, column, budget), *(run_id(source, row, column, s) for s in EXTRA_SEEDS[budget])]

        name = f"{source}-more-seeds"
        out[name] = TableSpec(name, (source, "more-seeds"), rows, columns, base.metrics, cell_runs, _per_seed,
                              items="seeds", extends=source)
    return out


TABLES.update(_more_seeds_tables())


def get_table(name: str) -> TableSpec:
    """The table called ``name``; ValueError listing the valid names otherwise."""
    if name not in TABLES:
        raise ValueError(f"table must be one of {list(TABLES)}, got {name!r}")
    return TABLES[name]


def _needed_runs(spec: TableSpec, budget: str) -> set[str]:
    """The runs a table needs to count as reproduced at ``budget``: all but its added rows'."""
    rows = [row for row in spec.rows if row not in spec.added_rows]
    return {run_id for row in rows for column in spec.columns for run_id in spec.cell_runs(row, column, budget)}


def available_budget(name: str, results_dir: str | Path = RESULTS_DIR) -> str:
    """``full`` if every run table ``name`` needs (its added rows aside) has a full-budget result, else ``quick``."""
    spec = get_table(name)
    full = _load(spec, "full", results_dir)
    return "full" if _needed_runs(spec, "full") <= set(full) else "quick"


def _load(spec: TableSpec, budget: str, results_dir) -> dict[str, dict]:
    """The stored results of every experiment of ``spec``, by run id."""
    return {k: v for experiment in spec.experiments for k, v in load_results(experiment, budget, results_dir).items()}


def _verification(spec: TableSpec, budget: str, results_dir: Path) -> dict | None:
    """The latest verification of each experiment of ``spec``, their outcomes together."""
    found = [v for e in spec.experiments if (v := latest_verification(e, budget, results_dir)) is not None]
    if not found:
        return None
    return {"at": max(v["at"] for v in found), "outcomes": [o for v in found for o in v["outcomes"]]}


def table(name: str, budget: str | None = None, results_dir: str | Path = RESULTS_DIR) -> pd.DataFrame:
    """Table ``name``: one line per (row, column, metric), ours beside the dissertation's.

    ``budget=None`` takes ``full`` when every needed full-budget result exists, else ``quick``.
    ``ours_std`` is the population std (ddof=0) over the items (test graphs for table 4.1), as
    the dissertation's ``± std`` is over its 40 test graphs; ``n`` counts the items.
    """
    spec = get_table(name)
    for experiment in spec.experiments:
        get_experiment(experiment)  # fail early on a table wired to an unknown experiment
    budget = available_budget(name, results_dir) if budget is None else check_budget(budget)
    results = _load(spec, budget, results_dir)
    paper = PAPER.get(name, {})
    lines = []
    for row in spec.rows:
        for column in spec.columns:
            run_ids = spec.cell_runs(row, column, budget)
            if spec.partial_cells:  # the runs that have finished, however many
                run_ids = [r for r in run_ids if r in results]
            have = bool(run_ids) and all(r in results for r in run_ids)  # else a cell is all its runs or nothing
            for metric in spec.metrics:
                if have:
                    values = spec.values([results[r] for r in run_ids], metric)
                    mean, std, n = float(np.mean(values)), float(np.std(values)), int(len(values))
                else:
                    mean, std, n = math.nan, math.nan, 0
                p_mean, p_std = paper.get((row, column, metric), (math.nan, math.nan))
                lines.append([row, column, metric, mean, std, n, p_mean, p_std, budget])
    df = pd.DataFrame(lines, columns=COLUMNS)
    shown = {r for row in spec.rows for column in spec.columns for r in spec.cell_runs(row, column, budget)}
    used = [results[r] for r in shown if r in results]  # the added rows too: say which code made every number
    df.attrs.update(
        table=name,
        eval_episodes=sorted({r["spec"]["params"]["eval_episodes"] for r in used if "eval_episodes" in r["spec"]["params"]}),
        code=code_summary({r["spec"]["run_id"]: r for r in used}, Path(results_dir) / budget / spec.experiments[0]),
        verification=_verification(spec, budget, Path(results_dir)),
    )
    return df


INTERVAL_COLUMNS = ["row", "column", "metric", "ours_mean", "ours_std", "ours_iqm", "iqm_ci_low", "iqm_ci_high",
                    "mean_ci_low", "mean_ci_high", "n", "paper_mean", "budget"]
"""the columns of :func:`intervals` (``report NAME --intervals --csv`` prints them as its header)"""


def cell_values(name: str, budget: str, results_dir: str | Path = RESULTS_DIR) -> dict[tuple[str, str, str], np.ndarray]:
    """The per-item values of every cell of table ``name`` that has all its runs, by (row, column, metric)."""
    spec = get_table(name)
    results = _load(spec, check_budget(budget), results_dir)
    out = {}
    for row in spec.rows:
        for column in spec.columns:
            run_ids = spec.cell_runs(row, column, budget)
            if all(r in results for r in run_ids):
                for metric in spec.metrics:
                    out[(row, column, metric)] = np.asarray(spec.values([results[r] for r in run_ids], metric), dtype=float)
    return out


def intervals(name: str, budget: str | None = None, results_dir: str | Path = RESULTS_DIR, reps: int | None = None) -> pd.DataFrame:
    """Table ``name`` with, per cell, the IQM and the 95% stratified bootstrap intervals of the IQM
    and of the mean over the cell's items (seeds, or test graphs for Tables 4.1.x): :mod:`cnaplib.stats`.

    Columns :data:`INTERVAL_COLUMNS`; a cell with no result, or with a NaN value, has NaN estimates;
    a cell of one item has its IQM and NaN intervals.
    """
    from . import stats

    df = table(name, budget, results_dir)
    budget = df["budget"].iloc[0] if len(df) else (budget or "quick")
    values = cell_values(name, budget, results_dir)
    reps = stats.REPS if reps is None else reps
    extra = []
    for line in df.itertuples(index=False):
        x = values.get((line.row, line.column, line.metric))
        if x is None or len(x) == 0 or not np.isfinite(x).all():
            extra.append([math.nan] * 5)
            continue
        extra.append([stats.iqm(x), *stats.bootstrap_ci(x, "iqm", reps=reps), *stats.bootstrap_ci(x, "mean", reps=reps)])
    df[["ours_iqm", "iqm_ci_low", "iqm_ci_high", "mean_ci_low", "mean_ci_high"]] = pd.DataFrame(extra, index=df.index)
    out = df[INTERVAL_COLUMNS].copy()
    out.attrs.update(df.attrs, reps=reps)
    return out


def format_intervals(df: pd.DataFrame) -> str:
    """A text rendering of :func:`intervals`: one line per cell, ours (mean ± std, IQM [95% CI]) beside the paper's mean."""
    name = df.attrs.get("table", "")
    d = TABLES[name].decimals if name in TABLES and TABLES[name].decimals is not None else None
    lines = []
    for line in df.itertuples(index=False):
        k = _DECIMALS.get(line.metric, 2) if d is None else d
        ours = _pm(line.ours_mean, line.ours_std, k, n=int(line.n))
        iqm = "—" if math.isnan(line.ours_iqm) else f"{line.ours_iqm:.{k}f}"
        if not math.isnan(line.iqm_ci_low):
            iqm += f" [{line.iqm_ci_low:.{k}f}, {line.iqm_ci_high:.{k}f}]"
        mean_ci = "—" if math.isnan(line.mean_ci_low) else f"[{line.mean_ci_low:.{k}f}, {line.mean_ci_high:.{k}f}]"
        paper = "" if math.isnan(line.paper_mean) else f"{line.paper_mean:g}"
        lines.append([DISPLAY_NAMES.get(line.row, line.row), line.column, METRIC_LABELS.get(line.metric, line.metric),
                      ours, mean_ci, iqm, int(line.n), paper])
    text = pd.DataFrame(lines, columns=["row", "column", "metric", "ours mean ± std", "mean 95% CI", "IQM [95% CI]", "n",
                                        "dissertation"]).to_string(index=False)
    return "\n".join([_title(name), "intervals: 95% stratified bootstrap over the items (rliable, percentile, "
                      f"{df.attrs.get('reps', 'default')} resamples)", text, provenance(df)])


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def _decimals(x: float, at_least: int) -> int:
    """Decimals to print a transcribed number without losing any of its digits."""
    text = repr(float(x))
    return max(at_least, min(4, len(text.split(".")[1].rstrip("0")))) if "." in text and "e" not in text else at_least


def _pm(mean: float, std: float, decimals: int, exact: bool = False, n: int | None = None) -> str:
    """'mean ± std'; '—' for no value; 'NaN' where values exist but one is NaN; '(n = 1)' for one value."""
    if n == 0 or (n is None and math.isnan(mean)):
        return "—"
    if math.isnan(mean):
        return "NaN"  # a stored NaN: the cell has values, and their mean is not a number
    if exact:  # paper numbers: every transcribed digit
        decimals = max(_decimals(mean, decimals), _decimals(std, decimals))
    if n == 1:
        return f"{mean:.{decimals}f} (n = 1)"  # one value has no spread: '± 0.0' would claim one
    return f"{mean:.{decimals}f} ± {std:.{decimals}f}"


def side_by_side(df: pd.DataFrame) -> pd.DataFrame:
    """A :func:`table` DataFrame pivoted for people: one line per row, one column per (column, metric).

    Each cell reads ``ours mean ± std | paper mean ± std`` (only ours for a metric the
    dissertation does not publish). The notebooks display this; :func:`format_table` prints it.
    """
    name = df.attrs.get("table", "")
    columns = list(dict.fromkeys(df["column"]))
    metrics = list(dict.fromkeys(df["metric"]))
    rows = list(dict.fromkeys(df["row"]))
    published = set(df.loc[df["paper_mean"].notna(), "metric"])
    decimals = TABLES[name].decimals if name in TABLES else None
    spec = TABLES.get(name)
    cells = {}
    for line in df.itertuples(index=False):
        d = _DECIMALS.get(line.metric, 2) if decimals is None else decimals
        text = _pm(line.ours_mean, line.ours_std, d, n=int(line.n))
        if spec is not None and spec.partial_cells and 1 < line.n < len(spec.cell_runs(line.row, line.column, line.budget)):
            text += f" (n = {int(line.n)})"  # a cell still filling: how many of its seeds have finished
        if line.metric in published:
            text += f" | {_pm(line.paper_mean, line.paper_std, d, exact=True)}"
        cells[(line.row, line.column, line.metric)] = text
    out = pd.DataFrame(
        [[cells[(r, c, m)] for c in columns for m in metrics] for r in rows],
        index=[DISPLAY_NAMES.get(r, r) for r in rows],
        columns=[f"{c} {METRIC_LABELS.get(m, m)}" for c in columns for m in metrics],
    )
    out.index.name = "Graph type" if name in TABLES and TABLES[name].experiment == "table-4.1" else ""
    return out


def show(name: str, budget: str | None = None, metric: str | None = None, results_dir: str | Path = RESULTS_DIR) -> pd.DataFrame:
    """For notebooks: print where table ``name``'s numbers come from, return its :func:`side_by_side`
    (only ``metric``'s columns if given)."""
    df = table(name, budget, results_dir)
    print(provenance(df))
    if metric is not None:
        if metric not in set(df["metric"]):
            raise ValueError(f"metric must be one of {sorted(set(df['metric']))}, got {metric!r}")
        df = df[df["metric"] == metric]
    return side_by_side(df)


def format_table(df: pd.DataFrame) -> str:
    """A text rendering of a :func:`table` DataFrame: :func:`side_by_side`, then where the numbers come from."""
    name = df.attrs.get("table", "")
    published = set(df.loc[df["paper_mean"].notna(), "metric"])
    metrics = list(dict.fromkeys(df["metric"]))
    episodes = " or ".join(map(str, df.attrs.get("eval_episodes", []))) or "the"
    notes = [
        f"{METRIC_LABELS.get(m, m)}: ours only; {METRIC_NOTES.get(m, 'not in the dissertation').format(episodes=episodes)}"
        for m in metrics if m not in published
    ]
    return "\n".join(
        [_title(name), "each cell: ours mean ± std | dissertation mean ± std", side_by_side(df).to_string(), provenance(df), *notes]
    )


def _title(name: str) -> str:
    if name in PAPER_TABLES:
        paper = PAPER_TABLES[name]
        return f"{name.replace('table-', 'Table ')} (section {paper.section}): {paper.caption}"
    return name


def provenance(df: pd.DataFrame) -> str:
    """The lines that say where our numbers come from, and what is missing."""
    name = df.attrs.get("table", "")
    items = TABLES[name].items if name in TABLES else "items"
    budgets = ", ".join(sorted(set(df["budget"])))
    ns = sorted(set(int(n) for n in df["n"] if n > 0))
    text = f"ours: budget {budgets}; "
    text += f"n = {', '.join(map(str, ns))} {items} per cell, std over {items}" if ns else "no results yet"
    missing = df.loc[df["n"] == 0, ["row", "column"]].drop_duplicates()
    if len(missing) and name in TABLES:
        spec = TABLES[name]
        for budget in sorted(set(df["budget"])):
            declared = {run.run_id for e in spec.experiments for run in runs_of(e, budget)}
            cells = [(r, c) for r, c in missing.itertuples(index=False)]
            outside = [cell for cell in cells if not set(spec.cell_runs(*cell, budget)) <= declared]
            if len(cells) > len(outside):
                commands = "; ".join(f"python -m cnaplib reproduce {e} --budget {budget}" for e in spec.experiments)
                text += f"; {len(cells) - len(outside)} cells have no result yet ({commands})"
            if outside:
                text += f"; {len(outside)} cells are not part of the {budget} budget"
    if name in TABLES and TABLES[name].partial_cells:
        filling = {(r, c) for r, c, n, b in df[["row", "column", "n", "budget"]].itertuples(index=False)
                   if 0 < n < len(TABLES[name].cell_runs(r, c, b))}
        if filling:
            some = "1 cell has only some of its" if len(filling) == 1 else f"{len(filling)} cells have only some of their"
            text += f"; {some} {items} so far (n shown; the intervals wait for all of them)"
    if "code" in df.attrs:
        text += "\n" + describe(df.attrs["code"], df.attrs.get("verification"), TABLES[name].experiments if name in TABLES else "")
    if name in PAPER_TABLES:
        text += f"\ndissertation: std over {PAPER_TABLES[name].spread}"
    return text


PROGRESS_COLUMNS = ["experiment", "setting", "runs", "done", "running", "resumable", "current_code", "run_seconds",
                    "mean_run_seconds", "left_seconds"]
"""one line per setting (a run id without its seed) of :func:`progress`"""


def run_seconds(result: dict) -> float:
    """How long a finished run took: its process's ``wall_seconds``, or, where it reports a longer
    ``train_seconds`` (a MuJoCo run resumed from a checkpoint: its training over every process),
    that one; NaN where it records neither."""
    times = [float(result[k]) for k in ("wall_seconds", "train_seconds") if is_number(result.get(k))]
    return max(times) if times else math.nan


def progress(budget: str = "full", results_dir: str | Path = RESULTS_DIR, names=None) -> pd.DataFrame:
    """How far each experiment's sweep has come: per setting, the runs declared, finished, running
    now (a lock whose process is alive), stopped with a checkpoint to resume from
    (:mod:`cnaplib.checkpoints`) and made by the current code, the run time the finished
    ones took (:func:`run_seconds`: a resumed run's time over all its processes), and the time the
    rest would take at their setting's mean (NaN for a setting with no finished run to time it by).
    Times are as the runs took them, beside whatever else ran.
    ``attrs['verified']``: experiment -> (identical, sampled) of its verifications at the current code."""
    check_budget(budget)
    current, rows, verified = source_fingerprint(), [], {}
    for name in names or EXPERIMENTS:
        results = load_results(name, budget, results_dir)
        check = latest_verification(name, budget, Path(results_dir), current)
        if check is not None:
            verified[name] = (sum(bool(o.get("identical")) for o in check["outcomes"]), len(check["outcomes"]))
        settings: dict[str, list[str]] = {}
        for run in runs_of(name, budget):
            settings.setdefault(re.sub(r"-seed\d+", "", run.run_id), []).append(run.run_id)
        for setting, ids in settings.items():
            done = [results[i] for i in ids if i in results]
            seconds = [run_seconds(r) for r in done]
            waiting = [result_path(name, budget, i, results_dir) for i in ids if i not in results]
            live = [(pid := owner_of(path)) is not None and pid_alive(pid) for path in waiting]
            resumable = sum(not on and path.with_suffix(CHECKPOINT_SUFFIX).exists() for path, on in zip(waiting, live))
            mean = float(np.mean(seconds)) if seconds else math.nan
            rows.append({"experiment": name, "setting": setting, "runs": len(ids), "done": len(done), "running": sum(live),
                         "resumable": resumable,
                         "current_code": sum(r.get("code", {}).get("fingerprint") == current for r in done),
                         "run_seconds": float(np.sum(seconds)), "mean_run_seconds": mean,
                         "left_seconds": (len(ids) - len(done)) * mean if len(done) < len(ids) else 0.0})
    df = pd.DataFrame(rows, columns=PROGRESS_COLUMNS)
    df.attrs.update(budget=budget, results_dir=str(results_dir), verified=verified)
    return df


def _duration(seconds: float) -> str:
    if math.isnan(seconds):
        return "?"
    if seconds < 60:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def progress_view(df: pd.DataFrame) -> pd.DataFrame:
    """:func:`progress` for people, as a table: per setting, ``done`` as 'k/n', the mean time of a
    run and the time left as durations ('?' where no run has finished to time them by)."""
    view = pd.DataFrame({
        "experiment": df["experiment"], "setting": df["setting"],
        "done": [f"{d}/{n}" for d, n in zip(df["done"], df["runs"])],
        "running": df["running"], "resumable": df["resumable"],
        "by current code": df["current_code"],
        "a run": [_duration(x) for x in df["mean_run_seconds"]],
        "left": ["-" if d == n else _duration(x) for d, n, x in zip(df["done"], df["runs"], df["left_seconds"])],
    })
    return view.set_index(["experiment", "setting"])


def format_progress(df: pd.DataFrame) -> str:
    """One line per experiment that has begun, then the settings of each that is not finished."""
    started = df.groupby("experiment", sort=False)[["done", "running"]].sum().sum(axis=1) > 0
    lines = [f"progress of the {df.attrs.get('budget', '')} budget in {df.attrs.get('results_dir', '')}",
             f"{'experiment':<22} {'runs':>5} {'done':>5} {'running':>7} {'resumable':>9} {'by current code':>15} {'verified':>8} {'run time':>9}  left"]
    for name, g in df.groupby("experiment", sort=False):
        if not started[name]:
            continue
        left = g["left_seconds"]
        untimed = int((g["runs"] - g["done"])[left.isna()].sum())
        text = "-" if g["done"].sum() == g["runs"].sum() else _duration(left.sum(skipna=True))
        if untimed:
            text += f" + {untimed} runs of settings not timed yet"
        same, sampled = df.attrs.get("verified", {}).get(name, (0, 0))
        lines.append(f"{name:<22} {g['runs'].sum():>5} {g['done'].sum():>5} {g['running'].sum():>7} {g['resumable'].sum():>9} "
                     f"{g['current_code'].sum():>15} {f'{same}/{sampled}' if sampled else '-':>8} "
                     f"{_duration(g['run_seconds'].sum()):>9}  {text}")
    for name, g in df[df["done"] < df["runs"]].groupby("experiment", sort=False):
        if not started[name]:
            continue
        width = max(len(x) for x in g["setting"])
        lines += ["", f"{name}: {'setting':<{width}} {'done':>5} {'running':>7} {'resumable':>9} {'a run':>7}  left"]
        for r in g.itertuples(index=False):
            lines.append(f"{'':<{len(name) + 2}}{r.setting:<{width}} {f'{r.done}/{r.runs}':>5} {r.running:>7} {r.resumable:>9} "
                         f"{_duration(r.mean_run_seconds):>7}  {_duration(r.left_seconds)}")
    idle = [name for name in started.index if not started[name]]
    if idle:
        lines += ["", f"no result yet and none running: {', '.join(idle)}"]
    lines.append("\nresumable: stopped runs with a checkpoint, which the next reproduce continues; "
                 "verified: sampled runs rerun at the current code that came out identical bit for bit "
                 "(python -m cnaplib verify NAME); times are as the stored runs took them, beside whatever else ran then; "
                 "'left' is the unfinished runs at their setting's mean, '?' where none has finished")
    return "\n".join(lines)


__all__ = ["COLUMNS", "INTERVAL_COLUMNS", "PROGRESS_COLUMNS", "TABLES", "TableSpec", "available_budget", "cell_values", "format_intervals",
           "format_progress", "format_table", "get_table", "intervals", "progress", "progress_view", "provenance", "show", "side_by_side", "table"]
