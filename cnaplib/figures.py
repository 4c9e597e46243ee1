"""Figures of our results, with the dissertation's reading beside them.

A figure is drawn from the result files of one experiment, like a table (:mod:`cnaplib.report`):
:func:`figure_data` gathers the numbers as tidy DataFrames, :func:`draw` makes the matplotlib
figures, :func:`save_figure` writes them as PNG files next to the results
(``results/<budget>/<figure>/``) and returns the text that ``python -m cnaplib report`` prints.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .code_report import code_summary, describe, latest_verification
from .experiments import RESULTS_DIR, check_budget, load_results, runs_of
from . import learning_curves
from .learning_curves import CURVE_FIGURES
from .paper import FIGURE_READINGS

FIGURES = ("figure-4.2.2", "figure-4.4.2", "figure-4.4.3", "figure-4.4.4")
"""every figure ``report`` can draw (the MuJoCo learning curves: :mod:`cnaplib.learning_curves`)"""


def graph_layout(graph, seed: int = 0) -> dict:
    """Node positions for drawing ``graph`` (networkx): Kamada-Kawai per connected component, the
    components side by side on a grid, largest first, each scaled by the square root of its share
    of the nodes. Chapter 1 and the appendix on graph families draw with it."""
    import networkx as nx

    components = sorted(nx.connected_components(graph), key=len, reverse=True)
    cols = int(np.ceil(np.sqrt(len(components))))
    pos = {}
    for i, nodes in enumerate(components):
        sub = graph.subgraph(nodes)
        if len(nodes) == 1:
            local = {next(iter(nodes)): np.zeros(2)}
        else:  # a spring layout to start from, Kamada-Kawai to tidy it
            local = nx.kamada_kawai_layout(sub, pos=nx.spring_layout(sub, seed=seed))
        scale = np.sqrt(len(nodes) / graph.number_of_nodes())
        offset = 2.4 * np.array([i % cols, -(i // cols)])
        for node, xy in local.items():
            pos[node] = offset + scale * np.asarray(xy)
    return pos


def seed_values(runs: dict[str, dict], metric: str, **params) -> np.ndarray:
    """``metric`` of every run in ``runs`` whose spec has ``params``, one value per seed, in seed order.

    ``runs``: run id -> result, as :func:`cnaplib.experiments.load_results` gives them; e.g.
    ``seed_values(runs, "final", agent="xlvin-r", column="Acrobot-v1")``.
    """
    chosen = [r for r in runs.values() if all(r["spec"]["params"].get(k) == v for k, v in params.items())]
    chosen.sort(key=lambda r: r["spec"]["params"].get("seed", 0))
    return np.array([r[metric] for r in chosen], dtype=float)


def eval_curves(runs: dict[str, dict], rows, panels: dict[str, dict], *, ylabel: str, budget: str, labels=None):
    """The per-update evaluation curves of chapters 3 and 5: one panel per setting, one line per
    row (the mean over its seeds), a band from the seeds' min to max where there are several.

    ``runs``: run id -> result (:func:`cnaplib.experiments.load_results`), each with
    ``train.eval_means``; ``rows``: the agents, in legend order; ``panels``: panel title -> the
    spec params every run of that panel has (e.g. ``{"column": "Acrobot-v1"}``); ``labels``: row ->
    legend name (default the row). Rows whose mean curves are identical would hide one another, so
    they are drawn a little apart and the panel says so. Returns the matplotlib figure.
    """
    import matplotlib.pyplot as plt
    import seaborn as sns

    if not panels:
        raise ValueError("panels must name at least one panel (title -> spec params)")
    rows, labels = tuple(rows), labels or {}
    colours = dict(zip(rows, sns.color_palette()))
    styles = dict(zip(rows, [("-", "o"), ("--", "s"), (":", "^"), ("-.", "D")] * len(rows)))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.7 * len(panels), 3.9), layout="constrained", squeeze=False)
    for ax, (title, params) in zip(axes[0], panels.items()):
        curves = {}
        for row in rows:
            chosen = [r for r in runs.values() if r["spec"]["params"].get("agent") == row
                      and all(r["spec"]["params"].get(k) == v for k, v in params.items())]
            if chosen:
                curves[row] = np.array([r["train"]["eval_means"] for r in chosen], dtype=float)
        means = {row: c.mean(0) for row, c in curves.items()}
        same = [a for a in means if any(b != a and np.array_equal(means[a], means[b]) for b in means)]
        step = 0.01 * max(np.abs(np.concatenate(list(means.values()))).max(), 1.0) if means else 0.0
        for row, c in curves.items():
            offset = (same.index(row) - (len(same) - 1) / 2) * step if row in same else 0.0
            x = np.arange(1, c.shape[1] + 1)
            line, marker = styles[row]
            ax.plot(x, means[row] + offset, line, marker=marker, markevery=max(1, len(x) // 8), ms=5,
                    color=colours[row], label=labels.get(row, row))
            if len(c) > 1:
                ax.fill_between(x, c.min(0), c.max(0), color=colours[row], alpha=0.15)
        if len(same) > 1:
            level = np.mean([means[a].mean() for a in same])
            if all(np.ptp(means[a]) == 0 for a in same):  # flat lines: give the panel a readable scale
                ax.set_ylim(level - 25 * step, level + 25 * step)
            who = "all the agents" if len(same) == len(curves) else " and ".join(labels.get(a, a) for a in same)
            ax.text(0.5, 0.95, f"{who}: the same at every update\n(lines drawn {step:g} apart so that all show)",
                    transform=ax.transAxes, ha="center", va="top", fontsize=9)
        ax.set(title=title, xlabel="PPO update", ylabel=ylabel)
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=len(rows), frameon=False)
    n_seeds = len({r["spec"]["params"].get("seed") for r in runs.values()})
    fig.suptitle(f"Evaluation after every update ({budget} budget): " + (
        f"mean over {n_seeds} seeds, band = min..max" if n_seeds > 1 else "one seed (n = 1), no band"))
    return fig


def t_interval(values, confidence: float = 0.95) -> tuple[float, float]:
    """(low, high): the t-interval of the mean of ``values`` (one per seed) at ``confidence``."""
    from scipy import stats

    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or len(v) < 2:
        raise ValueError(f"values must be a flat sequence of at least 2 numbers, got shape {v.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    half = stats.t.ppf((1 + confidence) / 2, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return float(v.mean() - half), float(v.mean() + half)


def welch_interval(a, b, confidence: float = 0.95) -> tuple[float, float]:
    """(low, high): Welch's t-interval of ``mean(a) - mean(b)`` (unequal variances), one value per seed."""
    from scipy import stats

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim != 1 or b.ndim != 1 or len(a) < 2 or len(b) < 2:
        raise ValueError(f"a and b must be flat sequences of at least 2 numbers, got shapes {a.shape} and {b.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    diff = a.mean() - b.mean()
    if va + vb == 0:
        return float(diff), float(diff)
    dof = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    half = stats.t.ppf((1 + confidence) / 2, dof) * np.sqrt(va + vb)
    return float(diff - half), float(diff + half)


def check_figure(name: str) -> str:
    if name not in FIGURES:
        raise ValueError(f"figure must be one of {list(FIGURES)}, got {name!r}")
    return name


def available_budget(name: str, results_dir: str | Path = RESULTS_DIR) -> str:
    """``full`` if every full-budget run of the figure's experiment has a result, else ``quick``."""
    check_figure(name)
    if name in CURVE_FIGURES:
        return learning_curves.available_budget(name, results_dir)
    full = load_results(name, "full", results_dir)
    return "full" if {r.run_id for r in runs_of(name, "full")} <= set(full) else "quick"


def figure_data(name: str, budget: str | None = None, results_dir: str | Path = RESULTS_DIR) -> dict[str, pd.DataFrame]:
    """Figure 4.2.2's numbers, one line per seed and model: ``r2`` and ``success`` DataFrames
    (Figures 4.4.x: :func:`cnaplib.learning_curves.curve_data`)."""
    check_figure(name)
    if name in CURVE_FIGURES:
        return learning_curves.curve_data(name, budget, results_dir)
    budget = available_budget(name, results_dir) if budget is None else check_budget(budget)
    results = {k: r for k, r in load_results(name, budget, results_dir).items()
               if r["spec"]["params"].get("encoder", "conv") == "conv"}  # the figure's agent
    r2, success, curriculum = [], [], []
    for result in results.values():
        seed = result["spec"]["params"]["seed"]
        for model in result["models"]:
            for part in ("encoder", "executor"):
                for split, key in (("held-out mazes", part), ("fitting mazes", f"{part}_in_sample")):
                    r2.append({"seed": seed, "trained_up_to": model["trained_up_to"], "output": part, "cells": split, "r2": model["r2"][key]})
            for level, rate in model["test_success"].items():
                success.append({"seed": seed, "trained_up_to": model["trained_up_to"], "test_level": int(level), "success": rate})
        for record in result["curriculum"]:
            curriculum.append({"seed": seed, **{k: v for k, v in record.items() if k != "success_curve"}})
    out = {"r2": pd.DataFrame(r2), "success": pd.DataFrame(success), "curriculum": pd.DataFrame(curriculum)}
    code = code_summary(results, Path(results_dir) / budget / name)
    verification = latest_verification(name, budget, Path(results_dir))
    for df in out.values():
        df.attrs.update(figure=name, budget=budget, n_seeds=len(results), code=code, verification=verification)
    return out


def _seeds(n: int) -> str:
    return f"{n} seed" + ("" if n == 1 else "s")


def draw(data: dict[str, pd.DataFrame]):
    """(figure a, figure b): R-squared per level, and the success heatmap (trained level x test level)."""
    import matplotlib.pyplot as plt
    import seaborn as sns

    reading = FIGURE_READINGS["figure-4.2.2"]
    r2, success = data["r2"], data["success"]
    budget, n = r2.attrs.get("budget", "?"), r2.attrs.get("n_seeds", 0)
    fig_a, ax = plt.subplots(figsize=(8.5, 4))
    sns.lineplot(r2, x="trained_up_to", y="r2", hue="output", style="cells", markers=True, errorbar=("pi", 100), ax=ax)
    for key, colour in (("encoder_r2", "C0"), ("executor_r2", "C1")):
        ax.axhline(reading[key], color=colour, ls=":", lw=1)
        ax.annotate(f"dissertation, {key.split('_')[0]} ≈ {reading[key]}", (r2.trained_up_to.max(), reading[key]),
                    ha="right", va="bottom", fontsize=8, color=colour)
    levels = sorted(r2.trained_up_to.unique())
    ax.set_xticks(levels, ["untrained" if lv == 0 else str(lv) for lv in levels])
    ax.set(xlabel="trained up to level", ylabel="R² of a linear fit to V*",
           title=f"(a) How linearly z and X predict V* ({budget} budget, {_seeds(n)}; band: min-max)")
    floor = -0.5  # a fit worse than the mean on fresh mazes: shown at the floor, printed exactly in the text
    ax.set_ylim(max(floor, min(-0.05, r2.r2.min() - 0.05)), 1.05)
    if r2.r2.min() < floor:
        ax.text(0.01, 0.01, f"values below {floor} are cut off (minimum {r2.r2.min():.2f})", transform=ax.transAxes, fontsize=8)
    sns.move_legend(ax, "center left", bbox_to_anchor=(1.0, 0.5))
    fig_a.tight_layout()

    grid = success.groupby(["trained_up_to", "test_level"]).success.mean().unstack("test_level")
    grid.index = ["untrained" if lv == 0 else f"level {lv}" for lv in grid.index]
    fig_b, ax = plt.subplots(figsize=(max(6.0, 2.0 + 0.8 * grid.shape[1]), max(3.2, 1.4 + 0.5 * grid.shape[0])))
    sns.heatmap(100 * grid, annot=True, fmt=".0f", vmin=0, vmax=100, cmap="viridis", cbar_kws={"label": "success %"}, ax=ax)
    ax.tick_params(axis="y", rotation=0)
    ax.set(xlabel="test level (held-out mazes)", ylabel="model trained up to",
           title=f"(b) Success of the greedy policy on held-out mazes\n({budget} budget, mean of {_seeds(n)})")
    fig_b.tight_layout()
    return fig_a, fig_b


def summary_text(data: dict[str, pd.DataFrame]) -> str:
    """The numbers behind the figure, as printed tables."""
    r2, success, curriculum = data["r2"], data["success"], data["curriculum"]
    reading = FIGURE_READINGS["figure-4.2.2"]
    r2_table = r2.groupby(["trained_up_to", "output", "cells"]).r2.agg(["mean", "std", "min", "max"]).round(3)
    grid = (100 * success.groupby(["trained_up_to", "test_level"]).success.mean().unstack("test_level")).round(1)
    levels = curriculum.groupby("level").agg(updates=("updates", "mean"), passed=("passed", "sum"), train_success=("train_success", "mean"))
    return "\n".join([
        f"Figure 4.2.2 ({r2.attrs.get('budget')} budget, {_seeds(r2.attrs.get('n_seeds', 0))})",
        "(a) R² of V* from a linear fit on z (encoder) and X (executor), by the level trained up to (0 = untrained):",
        r2_table.to_string(),
        f"dissertation: encoder ≈ {reading['encoder_r2']}, executor ≈ {reading['executor_r2']}; {reading['source']}",
        "(b) success % on held-out mazes; rows: trained up to level, columns: test level:",
        grid.to_string(),
        "curriculum: PPO updates per level (mean over seeds), seeds that passed the 95% threshold, training-maze success:",
        levels.round(3).to_string(),
        *([describe(r2.attrs["code"], r2.attrs.get("verification"), r2.attrs.get("figure", ""))] if "code" in r2.attrs else []),
    ])


def save_figure(name: str, budget: str | None = None, results_dir: str | Path = RESULTS_DIR) -> tuple[str, list[Path]]:
    """Draw figure ``name`` into ``results_dir/<budget>/<name>/`` (PNG); return its text and the paths."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if check_figure(name) in CURVE_FIGURES:
        return learning_curves.save(name, budget, results_dir)
    data = figure_data(name, budget, results_dir)
    if data["r2"].empty:
        budget = data["r2"].attrs["budget"]
        return f"{name}: no results yet (python -m cnaplib reproduce {name} --budget {budget})", []
    out_dir = Path(results_dir) / data["r2"].attrs["budget"] / name
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix, fig in zip("ab", draw(data)):
        path = out_dir / f"{name}{suffix}.png"
        tmp = path.with_suffix(".tmp.png")
        fig.savefig(tmp, dpi=120)  # written whole, then moved into place
        tmp.replace(path)
        plt.close(fig)
        paths.append(path)
    return summary_text(data), paths


__all__ = ["FIGURES", "available_budget", "draw", "figure_data", "graph_layout", "save_figure", "seed_values", "summary_text", "t_interval", "welch_interval"]
