"""Figures 4.4.2-4.4.4: learning curves on MuJoCo, mean over seeds with a band, one panel per
environment (:mod:`cnaplib.experiments.mujoco` declares the runs).

:func:`curve_data` gathers the numbers as tidy DataFrames, :func:`draw` makes one matplotlib
figure, :func:`summary_text` prints the numbers behind it. :mod:`cnaplib.figures` dispatches
``report figure-4.4.x`` here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .code_report import code_summary, describe, latest_verification, machine_of
from .experiments import RESULTS_DIR, check_budget, load_results, runs_of
from .paper import DISPLAY_NAMES

CURVE_FIGURES = ("figure-4.4.2", "figure-4.4.3", "figure-4.4.4")


def available_budget(name: str, results_dir: str | Path = RESULTS_DIR) -> str:
    """``full`` if any full-budget run of the figure has a result (the full set takes several
    sessions of background running, so the figure shows what has finished), else ``quick``."""
    return "full" if load_results(name, "full", results_dir) else "quick"


def curve_data(name: str, budget: str | None = None, results_dir: str | Path = RESULTS_DIR) -> dict[str, pd.DataFrame]:
    """``curves``: one line per (environment, row, seed, steps) with the mean return of the last
    100 training episodes; ``seeds``: one line per run, in (environment, row, seed) order, with its
    ``final``, ``best-during-training``, ``train_seconds`` and ``machine``
    (:func:`cnaplib.code_report.machine_of`); ``summary``: one line per (environment, row) with
    ``final`` and ``best-during-training`` over seeds (mean, std, n), the seeds declared, the mean
    minutes a run took, and, where the figure's runs come from more than one kind of machine, which
    kinds made each row's (``machines``): minutes are only comparable on one kind."""
    budget = available_budget(name, results_dir) if budget is None else check_budget(budget)
    results = load_results(name, budget, results_dir)
    declared: dict[tuple[str, str], int] = {}
    for run in runs_of(name, budget):
        key = (run.params["env"], run.params["row"])
        declared[key] = declared.get(key, 0) + 1
    curves, per_seed = [], []
    for result in results.values():
        p = result["spec"]["params"]
        for steps, value in zip(result["curve"]["steps"], result["curve"]["mean_return"]):
            if value is not None:
                curves.append({"env": p["env"], "row": p["row"], "seed": p["seed"], "steps": steps, "mean_return": value})
        per_seed.append({"env": p["env"], "row": p["row"], "seed": p["seed"], "final": result["final"],
                         "best-during-training": result["best-during-training"], "train_seconds": result.get("train_seconds"),
                         "machine": machine_of(result)})
    seeds = pd.DataFrame(per_seed, columns=["env", "row", "seed", "final", "best-during-training", "train_seconds", "machine"])
    seeds = seeds.sort_values(["env", "row", "seed"], kind="stable").reset_index(drop=True)
    lines = []
    for (env, row), n_declared in declared.items():
        mine = seeds[(seeds.env == env) & (seeds.row == row)]
        line = {"env": env, "row": row, "n": len(mine), "declared": n_declared}
        for metric in ("final", "best-during-training"):
            values = mine[metric].astype(float)
            line[f"{metric} mean"] = values.mean() if len(values) else np.nan
            line[f"{metric} std"] = values.std(ddof=0) if len(values) > 1 else np.nan  # one seed has no spread
        line["minutes per run"] = mine.train_seconds.astype(float).mean() / 60 if len(mine) else np.nan
        if seeds.machine.nunique() > 1:
            line["machines"] = machine_labels(mine.machine, seeds.machine)
        lines.append(line)
    out = {"curves": pd.DataFrame(curves, columns=["env", "row", "seed", "steps", "mean_return"]),
           "seeds": seeds, "summary": pd.DataFrame(lines)}
    code = code_summary(results, Path(results_dir) / budget / name)
    verification = latest_verification(name, budget, Path(results_dir))
    for df in out.values():
        df.attrs.update(figure=name, budget=budget, code=code, verification=verification)
    return out


def machine_labels(machines: pd.Series, all_machines: pd.Series) -> str:
    """'2 AVX2 + 1 AVX512': how many of ``machines`` each kind made, each kind named by its vector
    instructions, or by those and its probe where two kinds of ``all_machines`` share them."""
    def short(kind: str) -> str:
        capability = kind.split(" (")[0]
        shared = sum(k.split(" (")[0] == capability for k in all_machines.unique()) > 1
        return kind if shared or kind == "unrecorded" else capability
    counts = machines.value_counts(sort=False)
    return " + ".join(f"{n} {short(kind)}" for kind, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0] == "unrecorded"))) or "none"


def seed_values(data: dict[str, pd.DataFrame], env: str, row: str, metric: str = "final") -> np.ndarray:
    """``metric`` of each seed of ``row`` on ``env`` in seed order, from :func:`curve_data`'s ``seeds``
    (a run without the metric, such as a ``best-during-training`` of no finished episode, is left out)."""
    seeds = data["seeds"]
    if metric not in ("final", "best-during-training", "train_seconds"):
        raise ValueError(f"metric={metric!r}: allowed are 'final', 'best-during-training', 'train_seconds'")
    mine = seeds[(seeds.env == env) & (seeds.row == row)][metric].astype(float)
    return mine.dropna().to_numpy()


def written_for(arms: dict[str, np.ndarray], seeds: list[int]) -> bool:
    """Whether the text a chapter cell checks still describes the store: the seed count of each arm
    (``arms``, row -> values, in order) is the one the text was written for (``seeds``). Where it is
    not, say so in the cell's output, so that a reader never takes an unchecked text for a checked
    one (the sweep lands seeds while the book's prose waits for its next rewrite)."""
    if len(seeds) != len(arms):
        raise ValueError(f"seeds={seeds!r}: give one count per arm ({len(arms)}: {', '.join(arms)})")
    counts = [len(v) for v in arms.values()]
    if counts == list(seeds):
        return True
    print(f"Note: the text below was written and checked for {seeds} seeds of "
          f"{', '.join(DISPLAY_NAMES.get(r, r) for r in arms)}; the store now holds {counts}, "
          "so its numbers are not checked against the ones above.")
    return False


def draw(data: dict[str, pd.DataFrame]):
    """One figure, a panel per environment: each row's mean curve over seeds, band ± one std."""
    import matplotlib.pyplot as plt

    curves, summary = data["curves"], data["summary"]
    envs = list(dict.fromkeys(summary.env))
    fig, axes = plt.subplots(1, len(envs), figsize=(6.5 * len(envs), 4.2), squeeze=False)
    rows = list(dict.fromkeys(summary.row))
    colours = {row: f"C{i % 10}" for i, row in enumerate(rows)}
    lines, seeds = {}, {}  # one legend for the figure: a row's line, and its seeds in each panel
    for ax, env in zip(axes[0], envs):
        mine_env = curves[curves.env == env]
        for row in rows:
            mine = mine_env[mine_env.row == row]
            if mine.empty:
                continue
            by_step = mine.groupby("steps").mean_return.agg(["mean", "std", "count"]).fillna(0.0)
            seeds[(row, env)] = int(mine.seed.nunique())
            ls = "--" if row.endswith("-untrained") or row in ("uniform", "sb3-ppo") else "-"
            marker = "o" if len(by_step) < 5 else None  # a curve of a point or two (the quick budget) stays visible
            (lines[row],) = ax.plot(by_step.index, by_step["mean"], ls, marker=marker, color=colours[row], lw=1.4)
            ax.fill_between(by_step.index, by_step["mean"] - by_step["std"], by_step["mean"] + by_step["std"],
                            color=colours[row], alpha=0.15, lw=0)
        ax.set(title=env, xlabel="environment steps", ylabel="mean return, last 100 training episodes")
        if mine_env.empty:  # a task whose runs have not landed yet
            ax.text(0.5, 0.5, "no runs yet", transform=ax.transAxes, ha="center", va="center", color="0.4")
            ax.set(xticks=[], yticks=[])
        else:
            ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.grid(alpha=0.3)
    labels = [f"{DISPLAY_NAMES.get(row, row)} ({' | '.join(str(seeds.get((row, env), 0)) for env in envs)})"
              for row in lines]
    axes[0][-1].legend(list(lines.values()), labels, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8,
                       title="row (seeds)" if len(envs) == 1 else f"row (seeds: {' | '.join(envs)})")
    budget = summary.attrs.get("budget", "?")
    fig.suptitle(f"{data['summary'].attrs.get('figure', '').replace('figure-', 'Figure ')}: learning curves "
                 f"({budget} budget; line: mean over seeds, band: ± one std)", fontsize=10)
    fig.tight_layout()
    return fig


def summary_text(data: dict[str, pd.DataFrame]) -> str:
    """The numbers behind the figure: final and best-during-training per row, with seeds counted."""
    summary = data["summary"]
    name = summary.attrs.get("figure", "")
    table = summary.copy()
    table["row"] = [DISPLAY_NAMES.get(r, r) for r in table.row]
    text = [f"{name.replace('figure-', 'Figure ')} ({summary.attrs.get('budget')} budget): final = greedy policy on fresh test "
            "episodes; best = largest mean of the last 100 training episodes; n of declared seeds",
            table.round(1).to_string(index=False)]
    if "code" in summary.attrs:
        text.append(describe(summary.attrs["code"], summary.attrs.get("verification"), name))
    return "\n".join(text)


def claim_verdicts(budget: str | None = None, results_dir: str | Path = RESULTS_DIR, metric: str = "final",
                   confidence: float = 0.95) -> pd.DataFrame:
    """Every claim of section 4.4.1 (:data:`cnaplib.paper.CURVE_CLAIMS`) against our runs.

    Per claim: our mean ``metric`` of both rows, the difference ``better - worse`` with Welch's
    t-interval over seeds, the seeds of each, and a verdict: *reproduced* (the interval lies above
    0), *reversed* (below 0), *not shown* (it covers 0); *too few seeds* under 2 seeds a row. A
    claim of no difference is an equivalence test with the margin ``m = claim.margin x |baseline
    mean|``: *consistent* where the whole interval lies within ``[-m, m]``, *reversed* where it lies
    below ``-m``, *not shown (CNAP better)* where above ``m``, else *not shown*: an interval that
    covers 0 only because it is wide says nothing about whether the two end alike.
    """
    from .figures import welch_interval
    from .paper import CURVE_CLAIMS

    lines, cache = [], {}
    for claim in CURVE_CLAIMS:
        if claim.figure not in cache:
            cache[claim.figure] = curve_data(claim.figure, budget, results_dir)
        data = cache[claim.figure]
        summary = data["summary"]
        better, worse = (seed_values(data, claim.env, row, metric) for row in (claim.better, claim.worse))
        line = {"figure": claim.figure, "env": claim.env, "claim": f"{DISPLAY_NAMES.get(claim.better, claim.better)} "
                f"{'≈' if claim.similar else '>'} {DISPLAY_NAMES.get(claim.worse, claim.worse)}",
                "dissertation": claim.quote, "n": f"{len(better)} / {len(worse)}",
                "ours": better.mean() if len(better) else np.nan, "baseline": worse.mean() if len(worse) else np.nan,
                "difference": better.mean() - worse.mean() if len(better) and len(worse) else np.nan,
                "low": np.nan, "high": np.nan, "budget": summary.attrs["budget"],
                "margin": claim.margin * abs(worse.mean()) if claim.similar and len(worse) else np.nan}
        if len(better) < 2 or len(worse) < 2:
            line["verdict"] = "too few seeds"
        else:
            line["low"], line["high"] = welch_interval(better, worse, confidence)
            covers = line["low"] <= 0 <= line["high"]
            if claim.similar:
                m = line["margin"]
                line["verdict"] = ("consistent" if -m <= line["low"] and line["high"] <= m else "reversed" if line["high"] < -m
                                   else "not shown (CNAP better)" if line["low"] > m else "not shown")
            else:
                line["verdict"] = "not shown" if covers else "reproduced" if line["low"] > 0 else "reversed"
        lines.append(line)
    out = pd.DataFrame(lines)
    out.attrs.update(metric=metric, confidence=confidence)
    return out


def save(name: str, budget: str | None = None, results_dir: str | Path = RESULTS_DIR) -> tuple[str, list[Path]]:
    """Draw figure ``name`` into ``results_dir/<budget>/<name>/<name>.png``; return its text and the path."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    data = curve_data(name, budget, results_dir)
    budget = data["summary"].attrs["budget"]
    if data["curves"].empty:
        return f"{name}: no results yet (python -m cnaplib reproduce {name} --budget {budget})", []
    out_dir = Path(results_dir) / budget / name
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.png"
    fig = draw(data)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)  # written whole, then moved into place
    tmp.replace(path)
    plt.close(fig)
    return summary_text(data), [path]
