"""Interval estimates for one table cell or one comparison, with rliable (Agarwal et al., 2021).

Every function takes the per-item values of a cell (one value per seed, or per test graph for
Tables 4.1.x) as a 1-D array and returns plain floats:

* :func:`iqm`: the interquartile mean, ``rliable.metrics.aggregate_iqm`` (scipy's
  ``trim_mean(x, 0.25)``: with 5 values, the mean of the middle 3);
* :func:`bootstrap_ci`: the 95% stratified bootstrap interval (percentile method) of the IQM
  or of the mean, ``rliable.library.get_interval_estimates``; one cell is one task, so the
  strata are the cell's items;
* :func:`probability_of_improvement` and :func:`poi_ci`: P(agent > baseline) of a random pair
  of runs, ties counting one half, with its interval from independent resampling of both arms;
* :func:`mean_difference_ci`: the same interval for ``mean(agent) - mean(baseline)``.

The bootstrap is seeded (``seed``, default :data:`SEED`), so a report prints the same interval
every time. ``reps`` defaults to :data:`REPS` = 2000 resamples, not rliable's 50000: with 5
seeds a percentile interval moves by well under the printed precision from 2000 to 50000
resamples, and every report stays interactive. An interval needs at least 2 values: with one,
each function returns ``(nan, nan)``, never a zero-width interval that would look certain.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np

REPS = 2000
"""bootstrap resamples per interval (rliable's default is 50000; see the module docstring)"""
SEED = 0
"""seed of every bootstrap, so that reports are deterministic"""
CONFIDENCE = 0.95
"""coverage of every interval"""
STATISTICS = ("iqm", "mean")
"""what :func:`bootstrap_ci` can take the interval of"""


def check_values(values, name: str = "values") -> np.ndarray:
    """``values`` as a 1-D float array; ValueError if it is empty, not 1-D, or holds NaN or inf."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of numbers, got shape {x.shape}")
    if x.size == 0:
        raise ValueError(f"{name} must hold at least one value, got an empty sequence")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} must be finite numbers, got {x.tolist()}")
    return x


def _check_options(reps: int, confidence: float) -> None:
    if not isinstance(reps, (int, np.integer)) or reps < 100:
        raise ValueError(f"reps must be an integer >= 100 (bootstrap resamples), got {reps!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie strictly between 0 and 1, got {confidence!r}")


@contextlib.contextmanager
def _seeded(seed: int):
    """rliable 1.2.0 resamples with the global ``np.random.choice`` (it ignores its random_state):
    seed that, and give the caller's global state back afterwards."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _interval(scores, func, reps: int, seed: int, confidence: float) -> tuple[float, float]:
    """rliable's percentile interval of ``func`` over ``scores`` (an array, or a list of arms)."""
    from rliable import library

    with _seeded(seed):
        _, intervals = library.get_interval_estimates({"x": scores}, func, reps=reps, confidence_interval_size=confidence)
    low, high = np.asarray(intervals["x"], dtype=float).ravel()
    return float(low), float(high)


def iqm(values) -> float:
    """Interquartile mean of ``values`` (rliable's ``aggregate_iqm``: 25% cut at each end)."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(check_values(values)[:, None]))


def bootstrap_ci(values, statistic: str = "iqm", reps: int = REPS, seed: int = SEED,
                 confidence: float = CONFIDENCE) -> tuple[float, float]:
    """95% (``confidence``) stratified bootstrap interval of the IQM or the mean of ``values``."""
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {list(STATISTICS)}, got {statistic!r}")
    x = check_values(values)
    _check_options(reps, confidence)
    if len(x) < 2:
        return math.nan, math.nan
    func = (lambda s: np.array([_iqm_sorted(s)])) if statistic == "iqm" else (lambda s: np.array([np.mean(s)]))
    return _interval(x[:, None], func, reps, seed, confidence)


def _iqm_sorted(x: np.ndarray) -> float:
    """The same statistic as rliable's ``aggregate_iqm`` (scipy's trim_mean: int(0.25 n) values cut
    at each end), by sorting: trim_mean's checks take ~0.3 ms a call, too slow for 2000 resamples
    of every cell (tests check the two agree)."""
    x = np.sort(x.ravel())
    cut = int(0.25 * len(x))
    return float(x[cut:len(x) - cut].mean())


def probability_of_improvement(agent, baseline) -> float:
    """P(a run of ``agent`` scores above a run of ``baseline``), ties one half (rliable's, via Mann-Whitney U)."""
    from rliable import metrics

    x, y = check_values(agent, "agent"), check_values(baseline, "baseline")
    return float(metrics.probability_of_improvement(x[:, None], y[:, None]))


def _poi_counts(x: np.ndarray, y: np.ndarray) -> float:
    """The same statistic as rliable's, by counting pairs: its Mann-Whitney U takes ~1 ms per call,
    too slow for 2000 resamples of every claim (tests check the two agree)."""
    x, y = x.ravel(), y.ravel()
    greater = (x[:, None] > y[None, :]).mean()
    ties = (x[:, None] == y[None, :]).mean()
    return float(greater + 0.5 * ties)


def poi_ci(agent, baseline, reps: int = REPS, seed: int = SEED, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Bootstrap interval of :func:`probability_of_improvement`, each arm resampled on its own."""
    x, y = check_values(agent, "agent"), check_values(baseline, "baseline")
    _check_options(reps, confidence)
    if len(x) < 2 or len(y) < 2:
        return math.nan, math.nan
    return _interval([x[:, None], y[:, None]], lambda a, b: np.array([_poi_counts(a, b)]), reps, seed, confidence)


def mean_difference_ci(agent, baseline, reps: int = REPS, seed: int = SEED,
                       confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Bootstrap interval of ``mean(agent) - mean(baseline)``, each arm resampled on its own."""
    x, y = check_values(agent, "agent"), check_values(baseline, "baseline")
    _check_options(reps, confidence)
    if len(x) < 2 or len(y) < 2:
        return math.nan, math.nan
    return _interval([x[:, None], y[:, None]], lambda a, b: np.array([a.mean() - b.mean()]), reps, seed, confidence)


__all__ = ["CONFIDENCE", "REPS", "SEED", "bootstrap_ci", "check_values", "iqm", "mean_difference_ci",
           "poi_ci", "probability_of_improvement"]
