"""Every claim of the dissertation's chapter 4, our interval for it, and a verdict.

:func:`verdicts` gives one line per claim; ``python -m cnaplib report verdicts --csv`` prints its
:data:`CSV_COLUMNS`. The claims:

* **accuracy** (Tables 4.1.1-4.1.3, per graph family and size): the executor's policy accuracy;
  ours is the mean over the cell's test graphs, with its 95% bootstrap interval over graphs.
* **comparison** (Tables 4.2.1, 4.3.1-4.3.3, per environment, bins or steps): XLVIN or CNAP beats
  the PPO baseline; the dissertation's gain is its agent mean minus its PPO mean; ours is our
  difference of means over seeds, with its 95% bootstrap interval (each arm resampled on its own)
  and the probability of improvement (column ``poi``, not in the CSV). One line per protocol we
  have: ``best-during-training`` (the dissertation's), ``final``, and those of any variant table
  in :data:`cnaplib.report.TABLES` named after the dissertation's (``table-4.2.1-as-coded``: the
  original code's protocol). Rows of ours beside the dissertation's (``ppo-separate``: PPO with a
  separate critic; ``*-separate`` agents) make no claims; :func:`likely_reason` cites them.
  Table 4.3.3 has no PPO row; its baseline is Table 4.3.1's PPO (10 bins). A cell that another
  table's claim already covers (Table 4.3.2's 10 bins, Table 4.3.3's 1 step) is listed once.
  Where five seeds left a claim open and its runs are cheap, ``more-seeds`` ran ten more
  (:mod:`cnaplib.experiments.more_seeds`): the claim is listed again over all fifteen, its
  protocol prefixed ``extra seeds`` and column ``extra_seeds`` true; :func:`counts` leaves these
  repeats out.
* **r2** (Figure 4.2.2, sections 4.2.2-4.2.3): the R² of a linear read-out of V* from the encoder's
  and the executor's output on held-out mazes, after the whole curriculum; ours over seeds.
* **curve** (Figures 4.4.2-4.4.4, :data:`cnaplib.paper.CURVE_CLAIMS`): from
  :func:`cnaplib.learning_curves.claim_verdicts` (Welch's interval of the difference of final
  rewards); the dissertation prints no number, so ``paper`` is NaN.

Decision rule. A comparison claim is *not reproduced* if ``ci_high`` is below half the
dissertation's gain (even half the gain it reports is ruled out), else *reproduced* if
``ci_low > 0`` (our gain is positive beyond noise), else *inconclusive*. The refinement of the
plain rule (reproduced if ``ci_low > 0``, not reproduced if ``ci_high < gain``): a table claims a
number, and a gain of 0.04 reward where the dissertation prints 68 is a different result even
though it is positive; ruling out only the full gain would call a gain of 95% of it, measured
tightly, not reproduced. Half the gain sits between the two. A value claim (accuracy, R²) is *not reproduced* if our interval
lies entirely outside ``[paper - tol, paper + tol]``, *reproduced* if it overlaps that band and is
at most ``4 tol`` wide, else *inconclusive* (the refinement: an interval wide enough to overlap
almost any band says nothing). Tolerances (:data:`TOLERANCES`): 1 accuracy point, as the
dissertation's own standard error of a mean over 40 graphs (std 2-7 points) is 0.3-1 point;
0.05 R², as the dissertation reads "R² ~ 0.85" and "~ 1.0" off a figure. Curve claims map
:func:`~cnaplib.learning_curves.claim_verdicts`'s words: reproduced and consistent -> reproduced
(*consistent*: the one claim of no difference, an equivalence test that needs the whole interval
within 10% of PPO's mean); reversed and not shown (CNAP better) -> not reproduced; not shown and
too few seeds -> inconclusive. Any claim with fewer than 2 values an arm has no interval: *inconclusive*; with no
results at all ``n = 0`` and ``ours`` NaN.

``n`` counts a claim's values: test graphs, or seeds (for a comparison, those of the smaller arm).
Budget: a claim uses the full budget where every run it needs has a full-budget result, else the
quick one (column ``budget``); a curve claim of section 4.4 uses it once both its arms have
:data:`MIN_FULL_SEEDS` full-budget seeds (the MuJoCo set takes several sessions to finish).
:func:`likely_reason` explains each *not reproduced* from results.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from . import stats
from .experiments import RESULTS_DIR, check_budget
from .paper import CURVE_CLAIMS, DISPLAY_NAMES, FIGURE_READINGS, PAPER
from .paper import TABLES as PAPER_TABLES

CSV_COLUMNS = ["claim", "source", "paper", "ours", "ci_low", "ci_high", "n", "verdict", "protocol", "budget"]
"""the exact header of ``report verdicts --csv``"""
EXTRA_COLUMNS = ["kind", "extra_seeds", "poi", "poi_low", "poi_high", "table", "row", "column", "baseline", "metric", "tolerance"]
"""further columns of :func:`verdicts`' DataFrame (not in the CSV)"""
VERDICTS = ("reproduced", "not reproduced", "inconclusive")
"""the three verdicts"""
TOLERANCES = {"accuracy": 1.0, "r2": 0.05}
"""half-width of the band around the dissertation's value within which a value claim agrees (see the docstring)"""
WIDE = 4.0
"""a value claim's interval wider than WIDE * tolerance is inconclusive"""
COMPARISON_TABLES = ("table-4.2.1", "table-4.3.1", "table-4.3.2", "table-4.3.3")
"""the dissertation's agent-over-PPO tables; variants named '<table>-<protocol>' are found in report.TABLES"""
EXTRA_SEEDS_LABEL = "extra seeds "
"""the protocol prefix of claims measured over more seeds than the dissertation's five
(:mod:`cnaplib.experiments.more_seeds`)"""
MIN_FULL_SEEDS = 2
"""full-budget seeds a curve claim needs in each arm before it is judged on them (an interval needs two)"""
BASELINE = "ppo"
"""the dissertation's baseline row"""
SEPARATE = "-separate"
"""the suffix of rows of ours with a separate critic ('ppo-separate', 'cnap-r-separate'): evidence, not claims"""
CURVE_VERDICTS = {"reproduced": "reproduced", "consistent": "reproduced", "reversed": "not reproduced",
                  "not shown (CNAP better)": "not reproduced", "not shown": "inconclusive", "too few seeds": "inconclusive"}
"""learning_curves.claim_verdicts' words -> ours"""


def value_verdict(low: float, high: float, paper: float, tolerance: float) -> str:
    """The decision rule for a value claim (see the module docstring)."""
    if math.isnan(low) or math.isnan(high) or math.isnan(paper):
        return "inconclusive"
    if high < paper - tolerance or low > paper + tolerance:
        return "not reproduced"
    return "reproduced" if high - low <= WIDE * tolerance else "inconclusive"


def comparison_verdict(low: float, high: float, paper_gain: float) -> str:
    """The decision rule for an agent-beats-baseline claim (see the module docstring)."""
    if math.isnan(low) or math.isnan(high):
        return "inconclusive"
    if not math.isnan(paper_gain) and high < paper_gain / 2:
        return "not reproduced"
    return "reproduced" if low > 0 else "inconclusive"


class _Cells:
    """Per-item values of report tables' cells, loaded once per (table, budget)."""

    def __init__(self, results_dir):
        self.results_dir, self._cache = results_dir, {}

    def values(self, table: str, budget: str) -> dict:
        from .report import cell_values

        if (table, budget) not in self._cache:
            self._cache[(table, budget)] = cell_values(table, budget, self.results_dir)
        return self._cache[(table, budget)]

    def pick(self, cells: list[tuple[str, str, str, str]], budget: str | None) -> tuple[str, list[np.ndarray | None]]:
        """The budget for ``cells`` [(table, row, column, metric)] (full where all are complete) and their values."""
        if budget is None:
            budget = "full" if all(c[1:] in self.values(c[0], "full") for c in cells) else "quick"
        return budget, [self.values(c[0], budget).get(c[1:]) for c in cells]


def _name(key: str) -> str:
    return DISPLAY_NAMES.get(key, key)


def _line(**fields) -> dict:
    line = dict.fromkeys(CSV_COLUMNS + EXTRA_COLUMNS, math.nan)
    line["extra_seeds"] = False
    line.update(fields)
    return line


def _usable(x) -> bool:
    return x is not None and len(x) > 0 and bool(np.isfinite(x).all())


def _accuracy_claims(cells: _Cells, budget: str | None) -> list[dict]:
    from .report import TABLES

    lines = []
    for name in ("table-4.1.1", "table-4.1.2", "table-4.1.3"):
        spec = TABLES[name]
        for row in spec.rows:
            for column in spec.columns:
                paper = PAPER[name].get((row, column, "accuracy"), (math.nan,))[0]
                b, (x,) = cells.pick([(name, row, column, "accuracy")], budget)
                ours, low, high, n = math.nan, math.nan, math.nan, 0 if x is None else len(x)
                if _usable(x):
                    ours, (low, high) = float(np.mean(x)), stats.bootstrap_ci(x, "mean")
                tol = TOLERANCES["accuracy"]
                lines.append(_line(claim=f"{_name(row)} {column}: accuracy {paper:g}%", source=name.replace("table-", "Table "),
                                   paper=paper, ours=ours, ci_low=low, ci_high=high, n=n,
                                   verdict=value_verdict(low, high, paper, tol), protocol="40 test graphs per cell",
                                   budget=b, kind="accuracy", table=name, row=row, column=column, metric="accuracy",
                                   tolerance=tol))
    return lines


def _variants(base: str, extra_seeds: bool = True) -> list[tuple[str, str]]:
    """(table name, protocol prefix) of the dissertation's table ``base`` and its variants in
    report.TABLES: another protocol ('table-4.2.1-as-coded': 'as-coded '), and, unless
    ``extra_seeds`` is false, the tables that extend one with more seeds ('table-4.2.1-more-seeds':
    'extra seeds ', 'table-4.2.1-as-coded-more-seeds': 'as-coded extra seeds ')."""
    from .report import TABLES

    def prefix(name: str) -> str:
        extends = TABLES[name].extends
        if extends is not None:
            return prefix(extends) + EXTRA_SEEDS_LABEL
        return "" if name == base else name[len(base) + 1:] + " "

    return [(base, "")] + [(name, prefix(name)) for name in TABLES
                           if name.startswith(base + "-") and (extra_seeds or TABLES[name].extends is None)]


def _baseline_cell(name: str, base: str, column: str, paper_column: str):
    """((table, row, column) of the PPO cell a claim compares with, the dissertation's PPO (mean, std)), or None."""
    from .report import TABLES

    if BASELINE in TABLES[name].rows:
        return (name, BASELINE, column), PAPER[base].get((BASELINE, paper_column, "best-during-training"))
    t431 = "table-4.3.1" + name[len(base):]  # Table 4.3.3 prints no PPO: Table 4.3.1's (10 bins, 1 step)
    if base == "table-4.3.3" and t431 in TABLES:
        return (t431, BASELINE, TABLES[t431].columns[0]), PAPER["table-4.3.1"].get(
            (BASELINE, PAPER_TABLES["table-4.3.1"].columns[0], "best-during-training"))
    return None


def _comparison_line(cells: _Cells, budget: str | None, base: str, name: str, prefix: str, row: str, column: str,
                     paper_column: str, metric: str, base_cell: tuple, paper_gain: float) -> dict:
    """One agent-over-PPO claim: our difference of means, its interval and the probability of improvement."""
    b, (x, y) = cells.pick([(name, row, column, metric), (*base_cell, metric)], budget)
    n = min(0 if x is None else len(x), 0 if y is None else len(y))
    ours = low = high = poi = poi_low = poi_high = math.nan
    if _usable(x) and _usable(y):
        ours = float(np.mean(x) - np.mean(y))
        low, high = stats.mean_difference_ci(x, y)
        poi = stats.probability_of_improvement(x, y)
        poi_low, poi_high = stats.poi_ci(x, y)
    where = PAPER_TABLES[base].columns[0] if base == "table-4.3.1" else paper_column
    return _line(claim=f"{_name(row)} > {_name(BASELINE)}, {where}", source=base.replace("table-", "Table "),
                 paper=paper_gain, ours=ours, ci_low=low, ci_high=high, n=n, verdict=comparison_verdict(low, high, paper_gain),
                 protocol=prefix + metric, budget=b, kind="comparison", poi=poi, poi_low=poi_low, poi_high=poi_high,
                 table=name, row=row, column=column, baseline=BASELINE, metric=metric, base_table=base_cell[0],
                 extra_seeds=prefix.endswith(EXTRA_SEEDS_LABEL),
                 base_column=base_cell[2], paper_column=paper_column)


def _comparison_claims(cells: _Cells, budget: str | None) -> list[dict]:
    from .report import TABLES

    lines, seen = [], set()
    for base in COMPARISON_TABLES:
        paper, published = PAPER[base], PAPER_TABLES[base].columns
        for name, prefix in _variants(base):
            spec = TABLES[name]
            # a variant may name its columns its own way ('10 bins'): same count, same order as the dissertation's
            renamed = len(spec.columns) == len(published) and not set(spec.columns) & set(published)
            for column in spec.columns:
                paper_column = dict(zip(spec.columns, published))[column] if renamed else column
                found = _baseline_cell(name, base, column, paper_column)
                if found is None:
                    continue
                base_cell, paper_base = found
                base_runs = tuple(TABLES[base_cell[0]].cell_runs(base_cell[1], base_cell[2], "full"))
                for row in spec.rows:
                    paper_agent = paper.get((row, paper_column, "best-during-training"))
                    if row == BASELINE or row.endswith(SEPARATE) or paper_agent is None or paper_base is None:
                        continue  # the baseline, a row of ours only, or a column of ours only (CartPole-v1-500)
                    for metric in spec.metrics:
                        key = (spec.experiments, tuple(spec.cell_runs(row, column, "full")), base_runs, prefix + metric)
                        if key in seen:
                            continue  # the same runs as a claim already listed (Table 4.3.2's 10 bins)
                        seen.add(key)
                        lines.append(_comparison_line(cells, budget, base, name, prefix, row, column, paper_column, metric,
                                                      base_cell, paper_agent[0] - paper_base[0]))
    return lines


def _r2_claims(results_dir, budget: str | None) -> list[dict]:
    from .figures import available_budget, figure_data

    b = available_budget("figure-4.2.2", results_dir) if budget is None else budget
    r2 = figure_data("figure-4.2.2", b, results_dir)["r2"]
    reading, lines = FIGURE_READINGS["figure-4.2.2"], []
    for part in ("encoder", "executor"):
        paper, tol = float(reading[f"{part}_r2"]), TOLERANCES["r2"]
        ours = low = high = math.nan
        n = 0
        if len(r2):
            last = r2[(r2.trained_up_to == r2.trained_up_to.max()) & (r2.output == part) & (r2.cells == "held-out mazes")]
            x = last.sort_values("seed").r2.to_numpy(dtype=float)
            n = len(x)
            if _usable(x):
                ours, (low, high) = float(x.mean()), stats.bootstrap_ci(x, "mean")
        lines.append(_line(claim=f"{part} output predicts V*: R² ≈ {paper:g}", source="Figure 4.2.2", paper=paper, ours=ours,
                           ci_low=low, ci_high=high, n=n, verdict=value_verdict(low, high, paper, tol),
                           protocol="held-out mazes, after the curriculum", budget=b, kind="r2", table="figure-4.2.2",
                           row=part, metric="r2", tolerance=tol))
    return lines


def _curve_claims(results_dir, budget: str | None) -> list[dict]:
    from .learning_curves import claim_verdicts

    budgets = ("full", "quick") if budget is None else (budget,)
    tables = {b: claim_verdicts(b, results_dir) for b in budgets}
    lines = []
    for i, claim in enumerate(CURVE_CLAIMS):
        for b in budgets:
            line = tables[b].iloc[i]
            n = min(int(k) for k in line["n"].split(" / "))
            # A MuJoCo run takes an hour and the set several sessions, so a curve claim takes the
            # full budget as soon as both arms have the two seeds an interval needs (n says how many
            # of the five); a quick run of a few thousand steps says nothing about a full one.
            if budget is not None or b == "quick" or n >= MIN_FULL_SEEDS:
                break
        lines.append(_line(claim=f"{line['claim']}, {claim.env}", source=claim.figure.replace("figure-", "Figure "),
                           paper=math.nan, ours=line["difference"], ci_low=line["low"], ci_high=line["high"], n=n,
                           verdict=CURVE_VERDICTS[line["verdict"]], protocol="final (Welch interval)", budget=b,
                           kind="curve", table=claim.figure, row=claim.better, column=claim.env, baseline=claim.worse,
                           metric="final"))
    return lines


def verdicts(budget: str | None = None, results_dir: str | Path = RESULTS_DIR) -> pd.DataFrame:
    """One line per claim (:data:`CSV_COLUMNS`, then :data:`EXTRA_COLUMNS`); ``budget=None`` picks per claim."""
    if budget is not None:
        check_budget(budget)
    cells = _Cells(results_dir)
    lines = [*_accuracy_claims(cells, budget), *_comparison_claims(cells, budget), *_r2_claims(results_dir, budget),
             *_curve_claims(results_dir, budget)]
    df = pd.DataFrame(lines)
    df["n"] = df["n"].astype(int)
    df.attrs["cells"] = cells
    return df


def counts(df: pd.DataFrame, extra_seeds: bool = False) -> pd.Series:
    """How many claims have each verdict (all three, zeros included). The lines over extra seeds
    repeat a five-seed line's claim, so they are left out unless ``extra_seeds``."""
    if not extra_seeds:
        df = df[~df["extra_seeds"].astype(bool)]
    return df["verdict"].value_counts().reindex(list(VERDICTS), fill_value=0)


def _as_text(df: pd.DataFrame, numbers) -> str:
    """``df`` as a text table, the ``numbers`` columns to 3 significant digits and NaN as '—'."""
    shown = df.copy()
    for column in numbers:
        shown[column] = shown[column].map(lambda v: "—" if pd.isna(v) else f"{v:.3g}")
    return shown.to_string(index=False)


def format_verdicts(df: pd.DataFrame) -> str:
    """A text rendering of :func:`verdicts`: the claims, then the counts."""
    c, extra = counts(df), int(df["extra_seeds"].astype(bool).sum())
    total = ", ".join(f"{v} {k}" for k, v in c.items())
    also = f" (and {extra} lines over extra seeds, protocol '{EXTRA_SEEDS_LABEL.strip()} ...', not counted)" if extra else ""
    return "\n".join([_as_text(df[CSV_COLUMNS], ("paper", "ours", "ci_low", "ci_high")), f"{c.sum()} claims: {total}{also}",
                      "decision rule: python -c 'import cnaplib.verdicts as v; print(v.__doc__)'"])


# --------------------------------------------------------------------------------------------
# Why a claim does not reproduce
# --------------------------------------------------------------------------------------------


def _mean(x) -> float:
    return float(np.mean(x)) if _usable(x) else math.nan


def claim_values(line, df: pd.DataFrame | None = None, results_dir: str | Path = RESULTS_DIR) -> tuple[np.ndarray, np.ndarray]:
    """The per-seed values (agent, baseline) behind a comparison claim (one line of :func:`verdicts`)."""
    if line["kind"] != "comparison":
        raise ValueError(f"line must be a comparison claim, got one of kind {line['kind']!r}")
    cells = df.attrs["cells"] if df is not None and "cells" in df.attrs else _Cells(results_dir)
    agent = cells.values(line["table"], line["budget"]).get((line["row"], line["column"], line["metric"]))
    base = cells.values(line["base_table"], line["budget"]).get((line["baseline"], line["base_column"], line["metric"]))
    empty = np.array([], dtype=float)
    return (empty if agent is None else agent), (empty if base is None else base)


def _reference_ppo(cells: _Cells, budget: str, column: str) -> dict:
    """Final rewards of the PPO implementations of the ppo-reference table on ``column``'s task (where run)."""
    from .report import TABLES

    if "ppo-reference" not in TABLES:
        return {}
    spec = TABLES["ppo-reference"]
    if column.endswith(("bins", "step", "steps")):  # Tables 4.3.x: all on MountainCarContinuous-v0
        column = "MountainCarContinuous-v0"
    column = next((c for c in spec.columns if c == column or c.startswith(column + " ")), None)
    if column is None:
        return {}
    values = cells.values("ppo-reference", budget)
    return {f"final_{row}": _mean(values.get((row, column, "final"))) for row in spec.rows
            if (row, column, "final") in values}


def likely_reason(line, df: pd.DataFrame | None = None, results_dir: str | Path = RESULTS_DIR) -> tuple[str, dict]:
    """The most likely reason a claim (one line of :func:`verdicts`) does not reproduce, and the numbers it rests on.

    Comparison claims: the shortfall ``paper gain - our gain`` splits exactly into the agent's part
    (dissertation agent - ours) and the baseline's (our PPO - the dissertation's); besides, the
    gain another protocol gives (best-during-training for a ``final`` claim, on the same runs:
    selection on test episodes; a variant table: the original code's protocol). The reason is the
    quick budget where the claim ran at it; else another protocol where it closes at least half
    the shortfall; else the larger of the agent's and the baseline's parts. The evidence also
    holds the ppo-reference table's final rewards (our PPO beside Stable-Baselines3's) and
    the ``ppo-separate`` row's mean where the table has one.
    Value claims: the budget, else the gap, with the in-sample R² (underfitting or not) or the
    accuracy of the planless reward-greedy policy beside it.
    """
    from .report import TABLES

    cells = df.attrs["cells"] if df is not None and "cells" in df.attrs else _Cells(results_dir)
    budget = line["budget"]
    evidence: dict = {"budget": budget}
    if line["kind"] == "comparison":
        values = cells.values(line["table"], budget)
        base_values = cells.values(line["base_table"], budget)
        agent = _mean(values.get((line["row"], line["column"], line["metric"])))
        base = _mean(base_values.get((line["baseline"], line["base_column"], line["metric"])))
        base_paper_table = line["source"].replace("Table ", "table-")
        paper_agent = PAPER[base_paper_table][(line["row"], line["paper_column"], "best-during-training")][0]
        paper_base = paper_agent - line["paper"]
        evidence.update(ours_agent=agent, ours_baseline=base, paper_agent=paper_agent, paper_baseline=paper_base,
                        shortfall=line["paper"] - line["ours"])
        parts = {"agent: our agent scores below the dissertation's": paper_agent - agent}
        if line["baseline"] == BASELINE:
            parts["baseline: our PPO scores above the dissertation's"] = base - paper_base
        evidence.update(_reference_ppo(cells, budget, line["paper_column"]))
        if line["metric"] == "final":  # the same runs, selected on their test episodes instead
            best = _mean(values.get((line["row"], line["column"], "best-during-training"))) - \
                _mean(base_values.get((line["baseline"], line["base_column"], "best-during-training")))
            evidence["gain_best_during_training"] = best
            parts["selection on test episodes: best-during-training gains more"] = best - line["ours"]
        if df is not None:
            for name, _ in _variants(base_paper_table, extra_seeds=False)[1:]:
                other = df[(df.table == name) & (df.row == line["row"]) & (df.column == line["column"])
                           & (df.baseline == line["baseline"]) & (df.metric == line["metric"])]
                if len(other) and np.isfinite(other.ours).any():
                    gain = float(other.ours.max())
                    evidence[f"gain_{name}"] = gain
                    parts[f"protocol: {name} gains more"] = gain - line["ours"]
        separate = base_values.get((BASELINE + SEPARATE, line["base_column"], line["metric"]))
        if separate is not None:
            evidence["ours_ppo_separate"] = _mean(separate)
        if budget == "quick":
            full_runs = [r for r in TABLES[line["table"]].cell_runs(line["row"], line["column"], "full")]
            evidence["full_runs_needed"] = len(full_runs)
            return "budget: only quick-budget results (fewer seeds, shorter training)", evidence
        parts = {k: v for k, v in parts.items() if np.isfinite(v)}
        evidence["parts"] = parts
        if not parts:
            return "no results to explain it", evidence
        # another protocol on the same runs explains it where it closes half the shortfall or more
        for k in [k for k in parts if k.startswith(("selection", "protocol"))]:
            if parts[k] >= evidence["shortfall"] / 2:
                return k, evidence
        split = {k: v for k, v in parts.items() if k.startswith(("agent", "baseline"))}
        return max(split, key=split.get), evidence
    if line["kind"] in ("accuracy", "r2"):
        evidence["gap"] = line["ours"] - line["paper"]
        if line["kind"] == "r2":
            from .figures import figure_data

            r2 = figure_data("figure-4.2.2", budget, results_dir)["r2"]
            last = r2[(r2.trained_up_to == r2.trained_up_to.max()) & (r2.output == line["row"])]
            evidence["r2_fitting_mazes"] = float(last[last.cells == "fitting mazes"].r2.mean())
            evidence["r2_held_out"] = float(last[last.cells == "held-out mazes"].r2.mean())
            if budget == "quick":
                return "budget: only quick-budget results", evidence
            if evidence["r2_fitting_mazes"] < line["paper"] - line["tolerance"]:
                return "underfitting: R² is as low on the mazes the read-out was fitted on", evidence
            return "generalisation: R² is high on the fitting mazes only", evidence
        greedy = cells.values(line["table"], budget).get((line["row"], line["column"], "reward-greedy-accuracy"))
        evidence["reward_greedy_accuracy"] = _mean(greedy)
        if budget == "quick":
            return "budget: only quick-budget results (a smaller executor training)", evidence
        return ("executor: our accuracy is " + ("below" if evidence["gap"] < 0 else "above") + " the dissertation's"), evidence
    evidence["difference"] = line["ours"]
    if budget == "quick":
        return "budget: only quick-budget results", evidence
    return "agent: the curves end the other way round", evidence


def reasons(df: pd.DataFrame, results_dir: str | Path = RESULTS_DIR) -> pd.DataFrame:
    """:func:`likely_reason` of every *not reproduced* claim: claim, source, protocol, reason, evidence."""
    out = []
    for _, line in df[df.verdict == "not reproduced"].iterrows():
        reason, evidence = likely_reason(line, df, results_dir)
        shown = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in evidence.items() if k != "parts"}
        out.append({"claim": line["claim"], "source": line["source"], "protocol": line["protocol"], "reason": reason,
                    "evidence": shown})
    return pd.DataFrame(out, columns=["claim", "source", "protocol", "reason", "evidence"])


# --------------------------------------------------------------------------------------------
# Two stores of the same runs
# --------------------------------------------------------------------------------------------

COMPARE_COLUMNS = ["claim", "source", "protocol", "kind", "paper", "here", "here_low", "here_high", "other", "other_low",
                   "other_high", "n_here", "n_other", "verdict_here", "verdict_other", "agree", "tolerance"]
"""the columns of :func:`compare_stores`' claims"""
CELL_COLUMNS = ["table", "row", "column", "metric", "mean_here", "mean_other", "difference", "low", "high", "n",
                "identical", "apart"]
"""the columns of :func:`compare_stores`' cells"""


def paired_interval(x, y, confidence: float = 0.95) -> tuple[float, float]:
    """(low, high): the t-interval of the mean of ``y - x`` over paired items (the same seed, the same
    test graph); ``(d, d)`` where every difference is the same ``d``."""
    from scipy import stats as scipy_stats

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or len(x) < 2:
        raise ValueError(f"x and y must be flat sequences of the same length >= 2, got shapes {x.shape} and {y.shape}")
    d = y - x
    half = scipy_stats.t.ppf((1 + confidence) / 2, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    return float(d.mean() - half), float(d.mean() + half)


def compare_stores(other_dir: str | Path, budget: str = "full", results_dir: str | Path = RESULTS_DIR
                   ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(claims, cells): every claim judged on ``results_dir`` and on ``other_dir``, side by side, and
    every table cell both hold, compared.

    ``other_dir`` holds a second sample of some of the same runs: made on a machine of other
    arithmetic, where a run need not repeat bit for bit (``book/appendix_provenance.md``), or by
    other code. ``claims`` (:data:`COMPARE_COLUMNS`) lists the claims the other store can judge
    (``n_other > 0``), with the estimate and verdict in each and whether the verdicts agree.
    ``cells`` (:data:`CELL_COLUMNS`) gives, for every cell of those claims' tables that both
    stores hold, the means, their difference (other - here) and the paired 95% t-interval of it
    over the cell's items, which are the same seeds or test graphs in both (:func:`paired_interval`);
    ``identical`` where every item is equal bit for bit, ``apart`` where the interval excludes 0.
    Were the two stores two samples of one distribution, about one cell in twenty would be apart
    by chance.
    """
    from .report import TABLES, cell_values

    check_budget(budget)
    here, other = verdicts(budget, results_dir), verdicts(budget, other_dir)
    keys = ["claim", "source", "protocol"]
    both = here.merge(other, on=keys, suffixes=("_here", "_other"))
    both = both[both.n_other > 0].reset_index(drop=True)
    claims = pd.DataFrame({
        **{k: both[k] for k in keys}, "kind": both.kind_here, "paper": both.paper_here,
        "here": both.ours_here, "here_low": both.ci_low_here, "here_high": both.ci_high_here,
        "other": both.ours_other, "other_low": both.ci_low_other, "other_high": both.ci_high_other,
        "n_here": both.n_here, "n_other": both.n_other, "verdict_here": both.verdict_here,
        "verdict_other": both.verdict_other, "agree": both.verdict_here == both.verdict_other,
        "tolerance": both.tolerance_here,
    }, columns=COMPARE_COLUMNS)
    bases = both["base_table_here"].dropna() if "base_table_here" in both else []
    tables = [t for t in dict.fromkeys([*both.table_here, *bases]) if t in TABLES]  # figures have no cells
    cells = []
    for table in tables:
        mine, theirs = cell_values(table, budget, results_dir), cell_values(table, budget, other_dir)
        for key in (k for k in mine if k in theirs):
            x, y = mine[key], theirs[key]
            low = high = math.nan
            if _usable(x) and _usable(y) and len(x) == len(y) > 1:
                low, high = paired_interval(x, y)
            cells.append(dict(zip(CELL_COLUMNS, (table, *key, _mean(x), _mean(y), _mean(y) - _mean(x), low, high,
                                                 len(x), bool(np.array_equal(x, y)), bool(low > 0 or high < 0)))))
    return claims, pd.DataFrame(cells, columns=CELL_COLUMNS)


def format_comparison(claims: pd.DataFrame, cells: pd.DataFrame) -> str:
    """A text rendering of :func:`compare_stores`: the claims, the cells, and what they add up to."""
    agree, apart, identical = int(claims.agree.sum()), int(cells.apart.sum()), int(cells.identical.sum())
    columns = ["claim", "source", "protocol", "paper", "here", "other", "n_here", "n_other", "verdict_here", "verdict_other", "agree"]
    return "\n".join([
        _as_text(claims[columns], ["paper", "here", "other"]),
        f"{len(claims)} claims judged in both stores: {agree} with the same verdict, {len(claims) - agree} with another",
        "",
        _as_text(cells, ["mean_here", "mean_other", "difference", "low", "high"]),
        f"{len(cells)} cells in both stores: {identical} identical bit for bit; {apart} whose paired 95% interval of "
        f"the difference (other - here) excludes 0 (two samples of one distribution: about {0.05 * len(cells):.0f} by chance)",
    ])


# --------------------------------------------------------------------------------------------
# The interval plot
# --------------------------------------------------------------------------------------------

COLOURS = {"reproduced": "tab:green", "not reproduced": "tab:red", "inconclusive": "tab:grey"}
"""a colour per verdict"""


def normalised(df: pd.DataFrame) -> pd.DataFrame:
    """Each claim's estimate and interval on its kind's common scale: a comparison's as a fraction of
    the dissertation's gain (1 = its gain, 0 = none), a value's as (ours - paper) / tolerance
    (within ±1 = within tolerance). Curve claims have no published number, and claims without
    results no estimate: both are left out."""
    out = []
    for _, line in df[df.kind.isin(["comparison", "accuracy", "r2"]) & df.ours.notna()].iterrows():
        if line.kind == "comparison":
            scale, shift, axis = abs(line.paper), 0.0, "gain / dissertation's gain"
        else:
            scale, shift, axis = line.tolerance, line.paper, "(ours - dissertation) / tolerance"
        if not scale or math.isnan(scale):
            continue
        label = f"{line.source}: {line.claim}" + (f" [{line.protocol}]" if line.kind == "comparison" else "")
        out.append({"label": label, "axis": axis, "verdict": line.verdict,
                    **{k: (line[k] - shift) / scale for k in ("ours", "ci_low", "ci_high")}})
    return pd.DataFrame(out, columns=["label", "axis", "verdict", "ours", "ci_low", "ci_high"])


def plot_intervals(df: pd.DataFrame):
    """Every claim's interval on :func:`normalised` scales, one panel per scale, coloured by verdict."""
    import matplotlib.pyplot as plt

    data = normalised(df)
    axes_names = list(dict.fromkeys(data.axis))
    heights = [max(2, 0.18 * (data.axis == a).sum()) for a in axes_names]
    fig, axes = plt.subplots(len(axes_names), 1, figsize=(9, sum(heights) + 1), gridspec_kw={"height_ratios": heights},
                             squeeze=False)
    for ax, name in zip(axes[:, 0], axes_names):
        part = data[data.axis == name].reset_index(drop=True)
        y = np.arange(len(part))[::-1]
        for yi, line in zip(y, part.itertuples()):
            colour = COLOURS[line.verdict]
            if np.isfinite(line.ci_low):
                ax.plot([line.ci_low, line.ci_high], [yi, yi], color=colour, lw=2)
            ax.plot([line.ours], [yi], "o", color=colour, ms=4)
        reference = (0, 1) if name.startswith("gain") else (-1, 1)
        for x in reference:
            ax.axvline(x, color="black", lw=0.8, ls=":" if x else "-")
        ax.set_yticks(y, part.label, fontsize=6)
        ax.set_xlabel(name)
        lo, hi = np.nanmin(part[["ci_low", "ours"]].to_numpy()), np.nanmax(part[["ci_high", "ours"]].to_numpy())
        ax.set_xlim(max(lo, -20) - 0.5, min(hi, 20) + 0.5)  # far outliers are cut at ±20 so the band stays visible
    handles = [plt.Line2D([], [], color=c, lw=2, label=v) for v, c in COLOURS.items()]
    axes[0, 0].legend(handles=handles, loc="lower right", fontsize=7)
    fig.tight_layout()
    return fig


def plot_comparison(claims: pd.DataFrame, labels: tuple[str, str] = ("this store", "the other store")):
    """:func:`compare_stores`' claims, one store's estimate against the other's with both intervals,
    on :func:`normalised`'s scales (a panel per scale); on the diagonal the two agree exactly.
    Green: the same verdict in both stores; red: another. ``labels``: the two stores' names."""
    import matplotlib.pyplot as plt

    panels = []
    for axis, kinds in (("gain / dissertation's gain", ["comparison"]), ("(ours - dissertation) / tolerance", ["accuracy", "r2"])):
        part = claims[claims.kind.isin(kinds) & claims.here.notna() & claims.other.notna()]
        if kinds == ["comparison"]:
            scale, shift = part.paper.abs(), 0.0
        else:
            scale, shift = part.tolerance, part.paper
        ok = (scale > 0) & np.isfinite(scale)
        if ok.any():
            panels.append((axis, part[ok], scale[ok], shift if np.isscalar(shift) else shift[ok]))
    fig, axes = plt.subplots(1, max(1, len(panels)), figsize=(5.2 * max(1, len(panels)), 4.8), squeeze=False)
    for ax, (axis, part, scale, shift) in zip(axes[0], panels):
        at = {k: ((part[k] - shift) / scale).to_numpy(dtype=float)
              for k in ("here", "here_low", "here_high", "other", "other_low", "other_high")}
        colours = np.where(part.agree, COLOURS["reproduced"], COLOURS["not reproduced"])
        ax.errorbar(at["here"], at["other"], xerr=np.abs([at["here"] - at["here_low"], at["here_high"] - at["here"]]),
                    yerr=np.abs([at["other"] - at["other_low"], at["other_high"] - at["other"]]), fmt="none",
                    ecolor="0.75", lw=0.8, zorder=1)
        ax.scatter(at["here"], at["other"], c=colours, s=14, zorder=2)
        lo = np.nanmin([at["here_low"], at["other_low"], at["here"], at["other"]])
        hi = np.nanmax([at["here_high"], at["other_high"], at["here"], at["other"]])
        lo, hi = max(lo, -20) - 0.5, min(hi, 20) + 0.5  # far outliers cut, as in plot_intervals
        ax.plot([lo, hi], [lo, hi], color="black", lw=0.8)
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_xlabel(f"{labels[0]}: {axis}")
        ax.set_ylabel(f"{labels[1]}: {axis}")
        ax.set_title(f"{len(part)} claims, {int(part.agree.sum())} with the same verdict", fontsize=9)
    handles = [plt.Line2D([], [], ls="", marker="o", color=COLOURS["reproduced"], label="same verdict"),
               plt.Line2D([], [], ls="", marker="o", color=COLOURS["not reproduced"], label="another verdict")]
    axes[0, 0].legend(handles=handles, loc="upper left", fontsize=7)
    fig.tight_layout()
    return fig


__all__ = ["CELL_COLUMNS", "COMPARE_COLUMNS", "CSV_COLUMNS", "TOLERANCES", "VERDICTS", "claim_values", "compare_stores",
           "comparison_verdict", "counts", "format_comparison", "format_verdicts", "likely_reason", "paired_interval", "plot_comparison",
           "normalised", "plot_intervals", "reasons", "value_verdict", "verdicts"]
