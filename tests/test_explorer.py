"""cnaplib.explorer: value iteration beside the executor, as a figure and as a widget."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from cnaplib.explorer import draw, explore, explorer_widget
from cnaplib.mdp import greedy_policy, random_mdp, value_iteration
from cnaplib.weights import load_pretrained


@pytest.fixture(scope="module")
def executor():
    return load_pretrained("erdos-renyi-20x5")


def test_explore_runs_value_iteration_and_the_executors_rollout(executor):
    seen = explore("caveman", 12, 3, 0.8, 4, executor=executor)
    vi = value_iteration(random_mdp("caveman", 12, 3, gamma=0.8, seed=4))
    np.testing.assert_array_equal(seen.vi, vi.values)
    np.testing.assert_array_equal(seen.executor, executor.predict_values(seen.mdp, vi.n_iterations))
    vi_greedy, ex_greedy = seen.greedy(seen.n_steps)
    np.testing.assert_array_equal(vi_greedy, vi.policy)
    np.testing.assert_array_equal(ex_greedy, greedy_policy(seen.mdp, seen.executor[-1]))


def test_draw_says_how_many_greedy_actions_differ(executor):
    seen = explore("erdos-renyi", 15, 4, 0.9, 1, executor=executor)
    fig = draw(seen, 2)
    differ = int((seen.greedy(2)[0] != seen.greedy(2)[1]).sum())
    assert f"greedy actions differ in {differ} of 15 states" in fig._suptitle.get_text()
    assert len(fig.axes) >= 3
    with pytest.raises(ValueError, match="step must lie in"):
        draw(seen, seen.n_steps + 1)


@pytest.mark.parametrize("kwargs, match", [(dict(family="hexagon"), "family must be one of"), (dict(gamma=1.0), "gamma"),
                                           (dict(n_states=0), "n_states")])
def test_bad_settings_are_refused_by_name(kwargs, match, executor):
    with pytest.raises(ValueError, match=match):
        explore(**kwargs, executor=executor)


def test_the_widget_recomputes_when_a_control_moves(executor):
    widget = explorer_widget(executor)
    before = widget.step.max
    widget.controls["n_states"].value = 30
    widget.controls["family"].value = "line"
    assert widget.step.value == widget.step.max and widget.step.max != before
