"""Figure 4.2.2's experiment: maze sets, the R-squared, the curriculum, the figure and its CLI."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cnaplib import experiments, figures
from cnaplib.experiments import figure_4_2_2 as me
from cnaplib.__main__ import main
from cnaplib.agents import make_agent

TINY = me.CurriculumConfig(levels=(1, 2), n_train=6, n_test=4, max_updates=2, check_every=1, check_mazes=4,
                           n_envs=2, steps_per_rollout=8, ppo_epochs=1, r2_mazes=3)


def test_linear_r2_against_independent_answers():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 3))
    y = x @ [1.0, -2.0, 0.5] + 3.0
    assert me.linear_r2(x, y, x, y) == pytest.approx(1.0)  # exactly affine: a perfect fit
    noisy = y + rng.normal(size=200)
    # One feature, in-sample: R-squared is the squared correlation.
    r = np.corrcoef(x[:, 1], noisy)[0, 1]
    assert me.linear_r2(x[:, 1:2], noisy, x[:, 1:2], noisy) == pytest.approx(r**2)
    # Features that carry nothing: about 0 in-sample, below 0 on fresh data is possible.
    junk = rng.normal(size=(200, 1))
    assert abs(me.linear_r2(junk, noisy, junk, noisy)) < 0.05


def test_maze_sets_are_disjoint_and_of_the_requested_levels():
    train, test = me.maze_sets(TINY)
    for level in TINY.levels:
        assert len(train[level]) == TINY.n_train and len(test[level]) == TINY.n_test
        assert all(m.level == level for m in train[level] + test[level])
        assert not set(train[level]) & set(test[level])
    again, _ = me.maze_sets(TINY)
    assert again == train  # seeded


@pytest.mark.parametrize("field, value", [("levels", (2, 1)), ("levels", ()), ("threshold", 1.0),
                                          ("max_updates", 0), ("r2_mazes", 10)])
def test_bad_curriculum_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"CurriculumConfig.{field}"):
        dataclasses.replace(TINY, **{field: value})


def test_cell_dataset_covers_every_reachable_cell_but_the_goal():
    train, _ = me.maze_sets(TINY)
    mazes = train[1][:3]
    agent = make_agent(me.AGENT, 3 * 8 * 8, 8, seed=0)
    data = me.cell_dataset(agent, mazes)
    n = sum(int((m.goal_distances > 0).sum()) for m in mazes)
    assert data["z"].shape == (n, 50) and data["X"].shape == (n, 50) and data["v"].shape == (n,)
    assert (data["v"] > -1).all() and (data["v"] <= 1).all()  # reachable cells: better than a bump


def test_curriculum_keeps_one_model_per_level_within_budget():
    train, _ = me.maze_sets(TINY)
    torch.manual_seed(0)
    agent = make_agent(me.AGENT, 3 * 8 * 8, 8, seed=0, encoder_shape=(3, 8, 8))
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    records, snapshots = me.train_curriculum(agent, train, TINY, seed=0)
    assert [r.level for r in records] == list(TINY.levels) and len(snapshots) == len(TINY.levels)
    for r in records:
        assert 0 <= r.updates <= TINY.max_updates and r.passed == (r.train_success > TINY.threshold)
        assert r.passed or r.updates == TINY.max_updates  # it only moves on early by passing
        assert r.success_curve[-1] == r.train_success
    assert any(not torch.equal(before[k], snapshots[-1][k]) for k in before)  # it trained


def test_reproduce_and_report_the_figure(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(me.BUDGET_CONFIGS, "quick", TINY)
    experiments.reproduce("figure-4.2.2", "quick", tmp_path, progress=False)
    result = experiments.load_results("figure-4.2.2", "quick", tmp_path)["xlvin-r-seed0"]
    assert [m["trained_up_to"] for m in result["models"]] == [0, 1, 2]
    data = figures.figure_data("figure-4.2.2", "quick", tmp_path)
    assert len(data["r2"]) == 3 * 2 * 2 and len(data["success"]) == 3 * 2
    assert data["success"].success.between(0, 1).all()
    assert main(["report", "figure-4.2.2", "--budget", "quick", "--results-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "R²" in out and "dissertation" in out and "figure written to" in out
    for suffix in "ab":
        png = tmp_path / "quick" / "figure-4.2.2" / f"figure-4.2.2{suffix}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    empty = tmp_path / "empty"
    text, paths = figures.save_figure("figure-4.2.2", "quick", empty)
    assert "no results yet" in text and paths == []
    with pytest.raises(ValueError, match="figure must be one of"):
        figures.figure_data("figure-9.9")


# --------------------------------------------------------------------------------------------
# The diagnostics of the R-squared argument (issue 13): V^pi of the agent's own policy, [z, X], v(s)
# --------------------------------------------------------------------------------------------


class _FixedPolicy(torch.nn.Module):
    """A stand-in agent whose greedy move at each observation is ``choose(maze, cell)``."""

    def __init__(self, mazes, choose):
        super().__init__()
        self.moves = {(m.goal, m.walls.tobytes(), c): choose(m, c) for m in mazes for c in map(tuple, np.argwhere(~m.walls))}

    def policy_and_value(self, obs):
        keys = []
        for o in obs.numpy():
            goal = tuple(int(i) for i in np.argwhere(o[1] > 0)[0])
            cell = tuple(int(i) for i in np.argwhere(o[2] > 0)[0])
            keys.append(self.moves[(goal, o[0].astype(bool).tobytes(), cell)])
        logits = torch.full((len(keys), 8), -10.0)
        logits[torch.arange(len(keys)), torch.tensor(keys)] = 10.0
        return torch.distributions.Categorical(logits=logits), torch.zeros(len(keys))


def _walk_straight(maze, cell, action, gamma):
    """The discounted return of always moving ``action`` from ``cell``, by the maze's rules."""
    from cnaplib.envs import MOVES

    total, discount, (r, c) = 0.0, 1.0, cell
    while True:
        r, c = r + MOVES[action][0], c + MOVES[action][1]
        if not (0 <= r < maze.shape[0] and 0 <= c < maze.shape[1]) or maze.walls[r, c]:
            return total - discount  # a bump: -1, the episode ends
        if (r, c) == maze.goal:
            return total + discount  # the goal: +1
        total, discount = total - 0.01 * discount, discount * gamma


def test_greedy_policy_values_against_walking_the_maze():
    from cnaplib.envs import MOVES, generate_levels

    mazes = [m for ms in generate_levels(3, (2, 5), seed=7).values() for m in ms]
    for action in (0, 3):
        agent = _FixedPolicy(mazes, lambda m, c, a=action: a)
        expected = [_walk_straight(m, cell, action, 0.99) for m in mazes for cell in map(tuple, np.argwhere(m.goal_distances > 0))]
        np.testing.assert_allclose(me.greedy_policy_values(agent, mazes), expected, atol=1e-9)

    def shortest(m, cell):  # a move one step closer to the goal, where there is one
        d = m.goal_distances
        for a, (dr, dc) in enumerate(MOVES):
            r, c = cell[0] + dr, cell[1] + dc
            if 0 <= r < m.shape[0] and 0 <= c < m.shape[1] and d[r, c] == d[cell] - 1 and d[cell] > 0:
                return a
        return 0

    v_pi = me.greedy_policy_values(_FixedPolicy(mazes, shortest), mazes)
    np.testing.assert_allclose(v_pi, me.maze_cells(mazes)["v"], atol=1e-6)  # an optimal policy has V^pi = V*


def test_diagnostics_of_a_run_and_of_results_made_before_them(tmp_path, monkeypatch):
    import json

    monkeypatch.setitem(me.BUDGET_CONFIGS, "quick", TINY)
    experiments.reproduce("figure-4.2.2", "quick", tmp_path, progress=False)
    df = me.diagnostics("quick", tmp_path)
    assert df.attrs["measured"]
    held = df[df.cells == "held-out mazes"]
    assert len(held) == 3 * 2 * 5  # models x targets x (four fits + the raw value head)
    fitted = df[df.cells == "fitting mazes"]
    # In sample, [z, X] explains at least what z or X alone does (least squares on a superset of features).
    for (model, target), group in fitted.groupby(["trained_up_to", "target"]):
        r2 = group.set_index("features").r2
        assert r2["joint"] >= max(r2["encoder"], r2["executor"]) - 1e-9
    result = experiments.load_results("figure-4.2.2", "quick", tmp_path)["xlvin-r-seed0"]
    assert all(m["r2"]["v_pi_gap"] >= -1e-9 for m in result["models"])  # V* bounds every policy's value
    # A result file from before the diagnostics: it still loads, the figure still reports, the diagnostics read NaN.
    path = tmp_path / "quick" / "figure-4.2.2" / "xlvin-r-seed0.json"
    stored = json.loads(path.read_text())
    for model in stored["models"]:
        model["r2"] = {k: v for k, v in model["r2"].items() if k in ("encoder", "executor", "encoder_in_sample", "executor_in_sample", "n_fit_cells", "n_score_cells")}
    path.write_text(json.dumps(stored))
    assert len(figures.figure_data("figure-4.2.2", "quick", tmp_path)["r2"]) == 3 * 2 * 2
    old = me.diagnostics("quick", tmp_path)
    assert not old.attrs["measured"] and old[old.target == "v_pi"].r2.isna().all()
    assert old[(old.target == "v_star") & old.features.isin(["encoder", "executor"])].r2.notna().all()
