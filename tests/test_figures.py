"""cnaplib.figures.eval_curves: the per-update evaluation curves of chapters 3 and 5."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from cnaplib.figures import eval_curves


def _run(agent, column, seed, means):
    return {"spec": {"params": {"agent": agent, "column": column, "seed": seed}}, "train": {"eval_means": list(means)}}


def test_eval_curves_draws_the_mean_of_each_row_and_a_band_over_seeds():
    runs = {f"{a}-{s}": _run(a, "Acrobot-v1", s, np.arange(4) + (10 if a == "xlvin-r" else 0) + s)
            for a in ("ppo", "xlvin-r") for s in (0, 1)}
    runs["other"] = _run("ppo", "CartPole-v1", 0, [99, 99, 99, 99])  # another panel's run: not drawn here
    fig = eval_curves(runs, ("ppo", "xlvin-r"), {"Acrobot": {"column": "Acrobot-v1"}}, ylabel="r", budget="full")
    ax = fig.axes[0]
    lines = {line.get_label(): line.get_ydata() for line in ax.get_lines()}
    np.testing.assert_allclose(lines["ppo"], np.arange(4) + 0.5)  # the mean of seeds 0 and 1
    np.testing.assert_allclose(lines["xlvin-r"], np.arange(4) + 10.5)
    assert len(ax.collections) == 2  # one min..max band per row with two seeds
    assert "mean over 2 seeds" in fig._suptitle.get_text()


def test_identical_curves_are_drawn_apart_and_the_panel_says_so():
    runs = {a: _run(a, "MountainCar-v0", 0, [-200.0] * 5) for a in ("ppo", "xlvin-r", "xlvin-b")}
    fig = eval_curves(runs, ("ppo", "xlvin-r", "xlvin-b"), {"MC": {"column": "MountainCar-v0"}}, ylabel="r", budget="quick")
    ax = fig.axes[0]
    ys = sorted(line.get_ydata()[0] for line in ax.get_lines())
    assert len(set(ys)) == 3 and np.isclose(np.mean(ys), -200.0)  # spread symmetrically around the true level
    assert any("the same at every update" in t.get_text() for t in ax.texts)
    assert "one seed" in fig._suptitle.get_text()


def test_eval_curves_needs_a_panel():
    with pytest.raises(ValueError, match="panels"):
        eval_curves({}, ("ppo",), {}, ylabel="r", budget="quick")
