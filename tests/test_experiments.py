"""The runner and results store: one JSON per run, resume, interruption, budgets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cnaplib import __version__, experiments
from cnaplib.experiments import EXPERIMENTS, Experiment, RunSpec, current_budget, reproduce, table_4_1
from cnaplib.io import read_json
from cnaplib.mdp import GRAPH_FAMILIES, greedy_policy, random_mdps, value_iteration
from fixtures_table_4_1 import small_table_4_1, tiny_executor  # noqa: F401 (pytest fixtures)

# --------------------------------------------------------------------------------------------
# A toy experiment: exercises the runner without any model
# --------------------------------------------------------------------------------------------


class Toy:
    """Three runs; ``execute`` squares a number, counts its calls and can fail on a chosen run."""

    def __init__(self, fail_on: str | None = None, exc: type[BaseException] = RuntimeError):
        self.calls: list[str] = []
        self.fail_on = fail_on
        self.exc = exc

    def runs(self, budget):
        return [RunSpec("toy", f"x{i}", {"x": i, "budget": budget}) for i in range(3)]

    def execute(self, run):
        self.calls.append(run.run_id)
        if run.run_id == self.fail_on:
            raise self.exc("simulated interruption")
        return {"per_item": [run.params["x"] ** 2]}


@pytest.fixture
def toy(monkeypatch):
    def install(**kwargs):
        t = Toy(**kwargs)
        monkeypatch.setitem(EXPERIMENTS, "toy", Experiment("toy", (), t.runs, t.execute))
        return t

    return install


def files(folder):
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_reproduce_writes_one_json_per_run_with_provenance(tmp_path, toy):
    t = toy()
    summary = reproduce("toy", "quick", tmp_path, progress=False)
    folder = tmp_path / "quick" / "toy"
    assert files(folder) == ["x0.json", "x1.json", "x2.json"]
    assert summary.executed == ["x0", "x1", "x2"] and summary.skipped == []
    r = read_json(folder / "x2.json")
    assert r["spec"] == {"experiment": "toy", "run_id": "x2", "params": {"x": 2, "budget": "quick"}}
    assert r["per_item"] == [4]
    assert r["budget"] == "quick"
    assert r["library_version"] == __version__
    assert r["command"].startswith("python -m cnaplib reproduce toy --budget quick")
    assert r["wall_seconds"] >= 0
    assert t.calls == ["x0", "x1", "x2"]


def test_second_reproduce_executes_nothing(tmp_path, toy):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    t = toy()
    summary = reproduce("toy", "quick", tmp_path, progress=False)
    assert t.calls == [] and summary.executed == [] and summary.skipped == ["x0", "x1", "x2"]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_interruption_leaves_complete_files_and_rerun_resumes(tmp_path, toy, exc):
    toy(fail_on="x1", exc=exc)
    with pytest.raises(exc):
        reproduce("toy", "quick", tmp_path, progress=False)
    folder = tmp_path / "quick" / "toy"
    assert files(folder) == ["x0.json"]  # no temporary or half-written file
    read_json(folder / "x0.json")  # and it parses
    t = toy()
    summary = reproduce("toy", "quick", tmp_path, progress=False)
    assert t.calls == ["x1", "x2"] and summary.skipped == ["x0"]
    assert files(folder) == ["x0.json", "x1.json", "x2.json"]


def test_stale_or_corrupt_result_is_redone(tmp_path, toy):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    folder = tmp_path / "quick" / "toy"
    stale = read_json(folder / "x0.json")
    stale["spec"]["params"]["x"] = 99
    (folder / "x0.json").write_text(json.dumps(stale))
    (folder / "x1.json").write_text("{ not json")
    t = toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    assert t.calls == ["x0", "x1"]
    assert read_json(folder / "x0.json")["spec"]["params"]["x"] == 0
    assert set(experiments.load_results("toy", "quick", tmp_path)) == {"x0", "x1", "x2"}


def test_budgets_are_separate_folders(tmp_path, toy):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    t = toy()
    reproduce("toy", "full", tmp_path, progress=False)
    assert t.calls == ["x0", "x1", "x2"]
    assert files(tmp_path / "full" / "toy") == ["x0.json", "x1.json", "x2.json"]


def test_run_ids_select_runs(tmp_path, toy):
    t = toy()
    reproduce("toy", "quick", tmp_path, progress=False, run_ids=["x2"])
    assert t.calls == ["x2"]
    with pytest.raises(ValueError, match="nope"):
        reproduce("toy", "quick", tmp_path, progress=False, run_ids=["nope"])


# --------------------------------------------------------------------------------------------
# Names and budgets
# --------------------------------------------------------------------------------------------


def test_unknown_experiment_names_the_value_and_the_valid_ones(tmp_path):
    with pytest.raises(ValueError, match="'table-9'") as e:
        reproduce("table-9", "quick", tmp_path, progress=False)
    assert "table-9" in str(e.value) and "table-4.1" in str(e.value)


def test_bad_budget_argument_names_the_value(tmp_path):
    with pytest.raises(ValueError, match="'medium'") as e:
        reproduce("table-4.1", "medium", tmp_path, progress=False)
    assert "quick" in str(e.value) and "full" in str(e.value)


def test_current_budget_reads_the_environment(monkeypatch):
    monkeypatch.delenv("CNAP_BUDGET", raising=False)
    assert current_budget() == "quick"
    monkeypatch.setenv("CNAP_BUDGET", "full")
    assert current_budget() == "full"
    monkeypatch.setenv("CNAP_BUDGET", "bogus")
    with pytest.raises(ValueError, match="CNAP_BUDGET") as e:
        current_budget()
    assert "'bogus'" in str(e.value) and "quick" in str(e.value)
    with pytest.raises(ValueError, match="bogus"):
        reproduce("table-4.1", None, "/nonexistent", progress=False)


# --------------------------------------------------------------------------------------------
# Table 4.1
# --------------------------------------------------------------------------------------------


def test_table_4_1_declares_every_cell():
    for budget, n in (("quick", 5), ("full", 40)):
        runs = experiments.runs_of("table-4.1", budget)
        assert len(runs) == 30
        cells = {(r.params["family"], r.params["n_states"], r.params["n_actions"]) for r in runs}
        assert cells == {(f, s, a) for f in GRAPH_FAMILIES for s, a in ((20, 5), (50, 10), (100, 20))}
        assert {r.params["n_graphs"] for r in runs} == {n}
        # test graphs never reuse the training seed (0) or the validation seed ([0, 1])
        assert all(r.params["seed"][0] == 2026 for r in runs)


def test_table_4_1_run_records_raw_per_graph_values(tmp_path, small_table_4_1):
    reproduce("table-4.1", "quick", tmp_path, progress=False, run_ids=["line-20x5"])
    r = read_json(tmp_path / "quick" / "table-4.1" / "line-20x5.json")
    n = small_table_4_1
    per_graph = r["per_graph"]
    assert {k: len(v) for k, v in per_graph.items()} == {k: n for k in ("mse", "accuracy", "reward-greedy-accuracy", "n_iterations")}
    assert r["executor"]["name"] == "erdos-renyi-20x5" and len(r["executor"]["sha256"]) == 64
    assert r["spec"]["params"]["executor_sha256"] == r["executor"]["sha256"]
    assert r["mean_n_iterations"] == pytest.approx(np.mean(per_graph["n_iterations"]))
    # the baseline, recomputed one graph at a time with the library's own functions
    mdps = random_mdps("line", n, 20, 5, seed=[2026, list(GRAPH_FAMILIES).index("line"), 20, 5])
    expected = [100 * np.mean(greedy_policy(m, np.zeros(20)) == value_iteration(m).policy) for m in mdps]
    assert per_graph["reward-greedy-accuracy"] == pytest.approx(expected)
    assert all(0 <= a <= 100 for a in per_graph["accuracy"]) and all(m >= 0 for m in per_graph["mse"])


def test_changed_executor_makes_results_stale(tmp_path, small_table_4_1, monkeypatch):
    reproduce("table-4.1", "quick", tmp_path, progress=False, run_ids=["star-20x5"])
    assert "star-20x5" in experiments.load_results("table-4.1", "quick", tmp_path)
    monkeypatch.setattr(table_4_1, "_executor_sha256", lambda name: "0" * 64)
    assert "star-20x5" not in experiments.load_results("table-4.1", "quick", tmp_path)
