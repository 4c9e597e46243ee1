"""The dissertation's published numbers, transcribed once, as reference data.

These are the dissertation's numbers, never ours: nothing in this module is computed. The
report (:mod:`cnaplib.report`) puts them beside what :mod:`cnaplib.experiments` measures.

Each table is typed in below in the dissertation's own layout (one text line per table row,
``mean std`` pairs in the printed column order), so it can be checked against the source by
eye, and parsed into::

    PAPER[table][(row, column, metric)] = (mean, std)

``row`` is a graph family as :data:`cnaplib.mdp.GRAPH_FAMILIES` names it (``"erdos-renyi"``) or
a model (``"xlvin-r"``); ``column`` is a size label ``"SxA"`` (``"20x5"``) or an environment id;
``metric`` is ``"mse"``, ``"accuracy"`` (%) or ``"best-during-training"`` (mean episodic reward
of the best evaluation during training, the protocol of the dissertation's code). :data:`DISPLAY_NAMES` holds the
printed names.
"""

from __future__ import annotations

from dataclasses import dataclass

DISPLAY_NAMES: dict[str, str] = {
    "erdos-renyi": "Erdős–Rényi",
    "barabasi-albert": "Barabási–Albert",
    "star": "Star",
    "caveman": "Caveman",
    "caterpillar": "Caterpillar",
    "lobster": "Lobster",
    "tree": "Tree",
    "grid": "Grid",
    "ladder": "Ladder",
    "line": "Line",
    "ppo": "PPO Baseline",
    "xlvin-r": "XLVIN-R",
    "xlvin-b": "XLVIN-B",
    "cnap-r": "CNAP-R",
    "cnap-b": "CNAP-B",
    # as-coded-ablation rows: our CartPole protocol with one difference of the original code switched on
    "default": "our protocol",
    "lr-1e-3": "+ Adam at lr 1e-3",
    "epochs-minibatches": "+ 1 epoch, minibatches of 128, drop_last",
    "mc-returns": "+ Monte-Carlo returns, truncation terminal",
    "clipped-value-loss": "+ clipped value loss (coef. 0.25)",
    "running-evaluation": "+ the code's per-update evaluation",
    "transe-baseline": "+ TransE loss on the baseline",
    "transe-data": "+ TransE negatives and s' as coded",
    "encoder-widths": "+ encoder obs-128-64-50",
    "max-aggregation": "+ max aggregation (pretrained with sum)",
    "as-coded": "all of them (as coded)",
    "minibatch-count": "reading: num_mini_batch = 128 as a count",
    "normalise": "reading: NormaliseWrapper on",
    "xlvin-r-random": "XLVIN-R, random processor",
    "ppo-transe": "PPO + TransE",
    "ppo-wide": "PPO, wide heads",
    "cnaplib": "PPO (cnaplib)",
    "stable-baselines3": "PPO (Stable-Baselines3)",
    "stable-baselines3-defaults": "PPO (Stable-Baselines3, its defaults)",
    "ppo-separate": "PPO, separate critic",
    "xlvin-r-separate": "XLVIN-R, separate critic",
    "xlvin-b-separate": "XLVIN-B, separate critic",
    "cnap-r-separate": "CNAP-R, separate critic",
    "sb3-ppo": "Gaussian PPO (Stable-Baselines3)",
    "expand-all": "CNAP-R Expand-All",
    "manual-gaussian": "CNAP-R Manual-Gaussian",
    "learnt-gaussian": "CNAP-R Learnt-Gaussian",
    "reuse-policy": "CNAP-R Reuse-Policy",
    "learnt-sampling": "CNAP-R Learnt-Sampling",
    "uniform": "CNAP-R Uniform",
    "learnt-gaussian-untrained": "CNAP-R Learnt-Gaussian, untrained",
    "learnt-sampling-untrained": "CNAP-R Learnt-Sampling, untrained",
}
"""printed name of every row key used in :data:`PAPER`"""


@dataclass(frozen=True)
class PaperTable:
    """Where a published table comes from and how its numbers were made."""

    caption: str
    """the dissertation's caption, shortened"""
    section: str
    """the section of the dissertation that holds it"""
    rows: tuple[str, ...]
    """row keys in printed order"""
    columns: tuple[str, ...]
    """column keys in printed order"""
    metrics: tuple[str, ...]
    """metric keys per column, in printed order"""
    spread: str
    """what its ``± std`` is taken over"""


# --------------------------------------------------------------------------------------------
# The transcriptions. Columns: for each column, for each metric, "mean std".
# --------------------------------------------------------------------------------------------

_TABLE_4_1_1 = """
erdos-renyi      0.57 0.7   98.1 2.7
barabasi-albert  0.47 0.5   98.6 2.2
"""

_TABLE_4_1_2 = """
star             2.22 4.4  100.0 0.0
caveman          1.66 1.1   98.1 2.7
caterpillar      1.33 1.4   97.6 3.2
lobster          1.44 2.5   97.4 4.0
tree             1.40 1.5   94.5 5.0
grid             0.66 0.7   94.1 6.1
ladder           0.68 0.7   90.1 5.9
line             1.02 1.0   90.8 6.6
"""

_TABLE_4_1_3 = """
erdos-renyi      0.49 0.2   98.8 1.5   1.96 0.2   99.4 0.8
barabasi-albert  0.48 0.3   99.1 1.3   1.98 0.2   99.3 0.9
star             1.12 1.1   99.9 0.4   2.07 0.8  100.0 0.2
caveman          0.62 0.2   98.0 2.1   1.98 0.2   97.5 1.3
caterpillar      0.71 0.3   94.0 3.7   1.93 0.2   96.7 1.5
lobster          0.76 0.3   91.2 4.5   1.96 0.2   94.6 2.0
tree             0.71 0.3   95.2 3.0   2.00 0.3   94.2 2.2
grid             0.58 0.3   92.4 4.0   2.02 0.2   91.2 3.0
ladder           0.70 0.2   92.2 3.8   2.05 0.2   90.8 3.1
line             0.84 0.3   90.0 4.3   2.10 0.2   87.6 3.5
"""

_TABLE_4_2_1 = """
ppo               94.1 22.2   -479.1 20.9   -200.0  0.0
xlvin-r          199.6  0.4   -265.5 64.6   -182.3 16.0
xlvin-b          186.3  6.85  -224.7 68.9   -162.2 18.3
"""

# Tables 4.3.2 and 4.3.3 print one line per (model, setting); typed here one line per model,
# the settings as columns, in the dissertation's order (5, 10, 15 bins; 1, 2, 3 steps).
_TABLE_4_3_1 = """
ppo      -4.96  1.24
cnap-r   63.41 37.89
cnap-b   55.73 45.10
"""

_TABLE_4_3_2 = """
ppo      -2.16  1.25   -4.96  1.24   -3.95  0.77
cnap-r   20.32 53.13   63.41 37.89   26.21 46.44
cnap-b   29.46 57.57   55.73 45.10   22.79 41.24
"""

_TABLE_4_3_3 = """
cnap-r   63.41 37.89   34.49 47.77   43.61 46.16
cnap-b   55.73 45.10   46.93 44.13   40.58 48.20
"""

_GRAPH_SPREAD = "the 40 test graphs of a cell"

TABLES: dict[str, PaperTable] = {
    "table-4.1.1": PaperTable(
        "MSE of the state-value function and accuracy of the policy on graphs like the training graphs",
        "4.1",
        ("erdos-renyi", "barabasi-albert"),
        ("20x5",),
        ("mse", "accuracy"),
        _GRAPH_SPREAD,
    ),
    "table-4.1.2": PaperTable(
        "Out-of-distribution graph structures, same size as the training graphs",
        "4.1",
        ("star", "caveman", "caterpillar", "lobster", "tree", "grid", "ladder", "line"),
        ("20x5",),
        ("mse", "accuracy"),
        _GRAPH_SPREAD,
    ),
    "table-4.1.3": PaperTable(
        "Out-of-distribution (larger) graph sizes",
        "4.1",
        ("erdos-renyi", "barabasi-albert", "star", "caveman", "caterpillar", "lobster", "tree", "grid", "ladder", "line"),
        ("50x10", "100x20"),
        ("mse", "accuracy"),
        _GRAPH_SPREAD,
    ),
    "table-4.2.1": PaperTable(
        "Mean episodic rewards of PPO Baseline and two XLVIN agents (100 test episodes)",
        "4.2.1",
        ("ppo", "xlvin-r", "xlvin-b"),
        ("CartPole-v1", "Acrobot-v1", "MountainCar-v0"),
        # The dissertation's code reports, per seed, the best of the evaluations it ran after
        # every PPO update: our metric "best-during-training" (cnaplib.experiments.table_4_2_1).
        ("best-during-training",),
        "5 seeds",
    ),
    # Section 4.3 ran the same code as 4.2.1 (best evaluation during training, 5 seeds).
    "table-4.3.1": PaperTable(
        "Mean episodic rewards of discretised PPO and two CNAP agents; 10 bins, one message-passing step",
        "4.3.1",
        ("ppo", "cnap-r", "cnap-b"),
        ("MountainCarContinuous-v0",),
        ("best-during-training",),
        "5 seeds",
    ),
    "table-4.3.2": PaperTable(
        "Mean episodic rewards with 5, 10 and 15 action bins; one message-passing step",
        "4.3.2",
        ("ppo", "cnap-r", "cnap-b"),
        ("5 bins", "10 bins", "15 bins"),
        ("best-during-training",),
        "5 seeds",
    ),
    "table-4.3.3": PaperTable(
        "Mean episodic rewards of CNAP with 1, 2 and 3 message-passing steps; 10 bins",
        "4.3.3",
        ("cnap-r", "cnap-b"),
        ("1 step", "2 steps", "3 steps"),
        ("best-during-training",),
        "5 seeds",
    ),
}
"""how each transcribed table is laid out and what its spread means"""

_TEXT = {
    "table-4.1.1": _TABLE_4_1_1,
    "table-4.1.2": _TABLE_4_1_2,
    "table-4.1.3": _TABLE_4_1_3,
    "table-4.2.1": _TABLE_4_2_1,
    "table-4.3.1": _TABLE_4_3_1,
    "table-4.3.2": _TABLE_4_3_2,
    "table-4.3.3": _TABLE_4_3_3,
}


def _parse(name: str) -> dict[tuple[str, str, str], tuple[float, float]]:
    """Turn one transcription into ``{(row, column, metric): (mean, std)}``, checking its shape."""
    spec = TABLES[name]
    keys = [(c, m) for c in spec.columns for m in spec.metrics]
    lines = [line.split() for line in _TEXT[name].strip().splitlines()]
    if [line[0] for line in lines] != list(spec.rows):
        raise AssertionError(f"{name}: transcribed rows {[line[0] for line in lines]} != {spec.rows}")
    out = {}
    for row, *numbers in lines:
        if len(numbers) != 2 * len(keys):
            raise AssertionError(f"{name}, row {row}: expected {2 * len(keys)} numbers, got {len(numbers)}")
        for i, (column, metric) in enumerate(keys):
            out[(row, column, metric)] = (float(numbers[2 * i]), float(numbers[2 * i + 1]))
    return out


PAPER: dict[str, dict[tuple[str, str, str], tuple[float, float]]] = {name: _parse(name) for name in TABLES}
"""``PAPER[table][(row, column, metric)] = (mean, std)``: the dissertation's numbers"""


def paper_value(table: str, row: str, column: str, metric: str) -> tuple[float, float] | None:
    """The dissertation's ``(mean, std)`` for one cell, or None where it publishes none."""
    if table not in PAPER:
        raise ValueError(f"table must be one of {list(PAPER)}, got {table!r}")
    return PAPER[table].get((row, column, metric))


# --------------------------------------------------------------------------------------------
# Figures: the dissertation prints no numbers for them; these are its text's readings.
# --------------------------------------------------------------------------------------------

FIGURE_READINGS: dict[str, dict[str, float | str]] = {
    "figure-4.2.2": {
        # Section 4.2.2: "Encoder's output only reaches around R^2 ~ 0.85 of fitting the ground-truth
        # V* values, while Executor's output successfully raises the predictability to R^2 ~ 1.0".
        "encoder_r2": 0.85,
        "executor_r2": 1.0,
        # Section 4.2.3: "trained models at level=3 or 4 already can generalise reasonably well to
        # more difficult maze levels".
        "generalises_from_level": 3,
        "source": "sections 4.2.2 and 4.2.3 (read from the text; Figure 4.2.2 has no printed numbers)",
    },
}
"""approximate values the dissertation's text reads off its figures"""


@dataclass(frozen=True)
class CurveClaim:
    """One comparison the dissertation's text draws from a learning-curve figure of section 4.4:
    row ``better`` ends above row ``worse`` on ``env`` (or, with ``similar``, the two end alike:
    their difference lies within ``margin`` times the ``worse`` row's mean, either way)."""

    figure: str
    env: str
    better: str
    worse: str
    quote: str
    """the dissertation's words"""
    similar: bool = False
    margin: float = 0.1
    """for a ``similar`` claim: how far apart two rows may end and still be alike, as a share of
    the baseline's mean (10%: "not much benefit" read as less than a tenth of the baseline)"""


CURVE_CLAIMS: tuple[CurveClaim, ...] = (
    *(CurveClaim("figure-4.4.2", "Swimmer-v5", s, "ppo", "all CNAPs outperformed the PPO Baseline (4.4.1 (i))")
      for s in ("expand-all", "manual-gaussian", "learnt-gaussian", "reuse-policy", "learnt-sampling")),
    *(CurveClaim("figure-4.4.2", "Swimmer-v5", s, "expand-all",
                 "Manual-Gaussian and Reuse-Policy performed better than Expand-All (4.4.1 (i))")
      for s in ("manual-gaussian", "reuse-policy")),
    *(CurveClaim("figure-4.4.3", "HalfCheetah-v5", s, "ppo", "CNAPs outperform the PPO Baseline ... in all cases (4.4.1 (ii))")
      for s in ("manual-gaussian", "learnt-gaussian", "reuse-policy", "learnt-sampling")),
    *(CurveClaim("figure-4.4.4", "Humanoid-v5", s, "ppo", "the gain from CNAPs with sampling is also significant in Humanoid (4.4.1 (iii))")
      for s in ("manual-gaussian", "reuse-policy")),
    CurveClaim("figure-4.4.4", "HumanoidStandup-v5", "manual-gaussian", "ppo",
               "Manual-Gaussian has a slight improvement over PPO Baseline (4.4.1 (iii))"),
    CurveClaim("figure-4.4.4", "HumanoidStandup-v5", "reuse-policy", "ppo",
               "Reuse-Policy does not display much benefit (4.4.1 (iii))", similar=True),
)
"""the claims of section 4.4.1, one per pair of curves compared (environments named as gymnasium's v5;
the dissertation ran v2)"""
