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
