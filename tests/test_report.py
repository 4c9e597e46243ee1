"""Report tables: exact columns, a line for every published cell, paper values, budgets, CLI."""

from __future__ import annotations

import io
import math

import numpy as np
import pandas as pd
import pytest

from cnaplib import experiments, report
from cnaplib.__main__ import main
from cnaplib.io import read_json
from cnaplib.paper import PAPER, TABLES as PAPER_TABLES
from fixtures_table_4_1 import make_small, tiny_executor  # noqa: F401 (pytest fixture)

HEADER = "row,column,metric,ours_mean,ours_std,n,paper_mean,paper_std,budget"
TABLE_4_1 = ("table-4.1.1", "table-4.1.2", "table-4.1.3")


@pytest.fixture(scope="module")
def store(tmp_path_factory, tiny_executor):
    """A results folder with every table-4.1 run at quick budget (small), and its patches active."""
    root = tmp_path_factory.mktemp("results")
    with pytest.MonkeyPatch.context() as mp:
        n = make_small(mp, tiny_executor)
        experiments.reproduce("table-4.1", "quick", root, progress=False)
        yield root, n, mp


@pytest.mark.parametrize("name", TABLE_4_1)
def test_table_has_the_columns_and_a_line_per_paper_cell(store, name):
    root, n, _ = store
    df = report.table(name, results_dir=root)
    assert list(df.columns) == report.COLUMNS == HEADER.split(",")
    cells = set(zip(df["row"], df["column"], df["metric"]))
    assert set(PAPER[name]) <= cells  # every published cell
    assert len(cells) == len(df)  # one line each
    paper = PAPER_TABLES[name]
    assert len(df) == len(paper.rows) * len(paper.columns) * (len(paper.metrics) + 1)
    assert (df["budget"] == "quick").all() and (df["n"] == n).all()


SPOT_CHECKS = {
    # A second transcription, by hand from the dissertation's pages, of some cells of every table:
    # the report's paper columns must give them (cnaplib.paper is the first transcription).
    "table-4.1.1": {("erdos-renyi", "20x5", "mse"): (0.57, 0.7), ("barabasi-albert", "20x5", "accuracy"): (98.6, 2.2)},
    "table-4.1.2": {("star", "20x5", "mse"): (2.22, 4.4), ("ladder", "20x5", "accuracy"): (90.1, 5.9)},
    "table-4.1.3": {("caveman", "50x10", "accuracy"): (98.0, 2.1), ("line", "100x20", "mse"): (2.10, 0.2)},
    "table-4.2.1": {("xlvin-r", "CartPole-v1", "best-during-training"): (199.6, 0.4),
                    ("ppo", "Acrobot-v1", "best-during-training"): (-479.1, 20.9)},
    "table-4.3.1": {("cnap-r", "MountainCarContinuous-v0", "best-during-training"): (63.41, 37.89)},
    "table-4.3.3": {("cnap-b", "3 steps", "best-during-training"): (40.58, 48.20)},
}


@pytest.mark.parametrize("name", sorted(SPOT_CHECKS))
def test_paper_columns_agree_with_a_second_transcription(tmp_path, name):
    df = report.table(name, results_dir=tmp_path).set_index(["row", "column", "metric"])
    for key, (mean, std) in SPOT_CHECKS[name].items():
        assert (df.loc[key, "paper_mean"], df.loc[key, "paper_std"]) == (mean, std), key
    ours_only = df[~df.index.get_level_values("metric").isin(PAPER_TABLES[name].metrics)]
    assert ours_only["paper_mean"].isna().all() and ours_only["paper_std"].isna().all()


def test_ours_values_are_the_stored_per_graph_values(store):
    root, n, _ = store
    df = report.table("table-4.1.3", results_dir=root).set_index(["row", "column", "metric"])
    raw = read_json(root / "quick" / "table-4.1" / "grid-100x20.json")["per_graph"]
    for metric in ("mse", "accuracy", "reward-greedy-accuracy"):
        line = df.loc[("grid", "100x20", metric)]
        assert line["ours_mean"] == pytest.approx(np.mean(raw[metric]))
        assert line["ours_std"] == pytest.approx(np.std(raw[metric]))
        assert len(raw[metric]) == n


def test_missing_results_are_nan_never_invented(tmp_path, store):
    df = report.table("table-4.1.1", results_dir=tmp_path)
    assert df["ours_mean"].isna().all() and df["ours_std"].isna().all() and (df["n"] == 0).all()
    assert df["paper_mean"].notna().sum() == len(PAPER["table-4.1.1"])
    assert "no result" in report.format_table(df)


def test_budget_none_prefers_complete_full_results(tmp_path, store):
    root, _, _ = store
    assert report.available_budget("table-4.1.1", root) == "quick"
    # full results for table 4.1.1's two cells only: enough for it, not for table 4.1.2
    experiments.reproduce("table-4.1", "full", tmp_path, progress=False, run_ids=["erdos-renyi-20x5", "barabasi-albert-20x5"])
    assert (report.table("table-4.1.1", results_dir=tmp_path)["budget"] == "full").all()
    df = report.table("table-4.1.2", results_dir=tmp_path)
    assert (df["budget"] == "quick").all() and df["ours_mean"].isna().all()


def test_bad_names_raise_naming_the_value(store):
    root, _, _ = store
    with pytest.raises(ValueError, match="'table-4.1.9'") as e:
        report.table("table-4.1.9", results_dir=root)
    assert all(name in str(e.value) for name in TABLE_4_1)
    with pytest.raises(ValueError, match="'medium'"):
        report.table("table-4.1.1", budget="medium", results_dir=root)


def test_format_table_shows_ours_and_paper(store):
    root, n, _ = store
    text = report.format_table(report.table("table-4.1.2", results_dir=root))
    for name in ("Star", "Caveman", "Line", "2.22 ± 4.40", "100.0 ± 0.0", "budget quick", f"n = {n} test graphs"):
        assert name in text, name


def test_cli_csv_has_the_exact_header_and_every_cell(store, capsys):
    root, _, _ = store
    for name in TABLE_4_1:
        assert main(["report", name, "--csv", "--results-dir", str(root)]) == 0
        out = capsys.readouterr().out
        assert out.splitlines()[0] == HEADER
        df = pd.read_csv(io.StringIO(out))
        assert len(df) == len(report.table(name, results_dir=root))
        assert set(PAPER[name]) <= set(zip(df["row"], df["column"], df["metric"]))


def test_cli_text_and_reproduce(store, tmp_path, capsys):
    root, _, _ = store
    assert main(["report", "table-4.1.1", "--results-dir", str(root)]) == 0
    assert "Erdős–Rényi" in capsys.readouterr().out
    # everything is there already: the CLI reproduce resumes and executes nothing
    assert main(["reproduce", "table-4.1", "--budget", "quick", "--results-dir", str(root), "--quiet"]) == 0
    assert "executed 0 runs, skipped 30" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [["report", "table-9"], ["reproduce", "table-9"], ["report", "table-4.1.1", "--budget", "medium"]],
)
def test_cli_bad_names_are_usage_errors(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_cli_bad_environment_budget_is_a_usage_error(monkeypatch, capsys):
    monkeypatch.setenv("CNAP_BUDGET", "bogus")
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "table-4.1"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "CNAP_BUDGET" in err and "bogus" in err


def test_paper_tables_are_complete():
    for name, spec in PAPER_TABLES.items():
        assert len(PAPER[name]) == len(spec.rows) * len(spec.columns) * len(spec.metrics)
        assert all(not math.isnan(m) and s >= 0 for m, s in PAPER[name].values())
    assert PAPER["table-4.1.3"][("line", "100x20", "accuracy")] == (87.6, 3.5)
    assert PAPER["table-4.2.1"][("xlvin-b", "CartPole-v1", "best-during-training")] == (186.3, 6.85)


def _toy_table(tmp_path, values):
    """Table 4.2.1 from hand-written results: XLVIN-R on CartPole with the given per-seed values."""
    from cnaplib.experiments import result_path, runs_of
    from cnaplib.io import atomic_write_json

    runs = {r.run_id: r for r in runs_of("table-4.2.1", "quick")}
    for seed, value in enumerate(values):
        run = runs[f"xlvin-r-CartPole-v1-seed{seed}"]
        result = {"spec": run.to_dict(), "best-during-training": value, "final": value,
                  "train": {"eval_means": [value], "episode_returns": [], "total_steps": 1}}
        atomic_write_json(result_path("table-4.2.1", "quick", run.run_id, tmp_path), result)


def test_one_seed_says_n_1_and_a_nan_shows_as_a_value(tmp_path, monkeypatch):
    from cnaplib.experiments import table_4_2_1

    monkeypatch.setitem(table_4_2_1.EVAL_EPISODES, "quick", 7)  # the declared runs test on 7 episodes
    _toy_table(tmp_path, [123.4])
    text = report.format_table(report.table("table-4.2.1", "quick", tmp_path))
    assert "123.4 (n = 1)" in text and "123.4 ± 0.0" not in text
    assert "the final policy on 7 fresh test episodes" in text  # what the stored runs used
    monkeypatch.setitem(table_4_2_1.SEEDS, "quick", (0, 1))
    _toy_table(tmp_path, [1.0, float("nan")])
    df = report.table("table-4.2.1", "quick", tmp_path)
    line = df[(df.row == "xlvin-r") & (df.column == "CartPole-v1") & (df.metric == "final")].iloc[0]
    assert line.n == 2 and math.isnan(line.ours_mean)
    cell = report.side_by_side(df).loc["XLVIN-R", "CartPole-v1 final"]
    assert cell == "NaN"  # not the '—' of a cell with no result


def test_csv_rounds_to_six_significant_digits(store, capsys):
    root, _, _ = store
    assert main(["report", "table-4.1.1", "--csv", "--results-dir", str(root)]) == 0
    body = capsys.readouterr().out.splitlines()[1:]
    numbers = [field for line in body for field in line.split(",")[3:8] if field and field != "nan"]
    assert numbers and all(len(x.lstrip("-").replace(".", "").lstrip("0")) <= 6 for x in numbers if "e" not in x)


def test_t_interval_is_scipys_interval_of_the_mean():
    from scipy import stats

    from cnaplib.figures import t_interval

    values = [-500.0, -137.4, -500.0, -420.0, -380.5]
    low, high = t_interval(values)
    expected = stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=stats.sem(values))
    assert (low, high) == pytest.approx(expected, rel=1e-12)
    assert t_interval([3.0, 3.0, 3.0]) == (3.0, 3.0)  # no spread, no width
    with pytest.raises(ValueError, match="at least 2"):
        t_interval([1.0])
    with pytest.raises(ValueError, match="confidence must lie in \\(0, 1\\), got 1.5"):
        t_interval([1.0, 2.0], 1.5)


def test_seed_values_picks_the_runs_of_a_setting_in_seed_order():
    from cnaplib.figures import seed_values

    def run(agent, seed, final):
        return {"spec": {"params": {"agent": agent, "column": "Acrobot-v1", "seed": seed}}, "final": final}

    runs = {"a2": run("ppo", 2, -3.0), "b0": run("xlvin-r", 0, -9.0), "a0": run("ppo", 0, -1.0), "a1": run("ppo", 1, -2.0)}
    assert seed_values(runs, "final", agent="ppo", column="Acrobot-v1").tolist() == [-1.0, -2.0, -3.0]
    assert seed_values(runs, "final", agent="ppo", column="CartPole-v1").size == 0


def test_graph_layout_places_every_node_and_keeps_components_apart():
    import networkx as nx

    from cnaplib.figures import graph_layout

    graph = nx.disjoint_union(nx.cycle_graph(6), nx.path_graph(3))
    graph.add_node(99)  # an isolated state
    pos = graph_layout(graph, seed=0)
    assert set(pos) == set(graph.nodes)
    boxes = []
    for nodes in nx.connected_components(graph):
        xy = np.array([pos[n] for n in nodes])
        boxes.append((xy.min(0), xy.max(0)))
    for i, (lo_a, hi_a) in enumerate(boxes):  # no two components' bounding boxes overlap
        for lo_b, hi_b in boxes[i + 1:]:
            assert (hi_a < lo_b).any() or (hi_b < lo_a).any()
    again = graph_layout(graph, seed=0)
    assert all(np.array_equal(pos[n], again[n]) for n in graph.nodes)  # one seed, one drawing


def test_added_rows_are_shown_but_not_needed_for_a_table_to_count_as_full(tmp_path):
    """A row of ours added later (ppo-separate) must not send a reproduced table back to the quick
    budget; it shows n = 0 until its runs land, and counts once they have."""
    from cnaplib.experiments import result_path, runs_of
    from cnaplib.io import atomic_write_json

    spec = report.get_table("table-4.2.1")
    assert "ppo-separate" in spec.added_rows and set(spec.added_rows) < set(spec.rows)
    runs = {r.run_id: r for r in runs_of("table-4.2.1", "full")}

    def write(run_ids):
        for run_id in run_ids:
            result = {"spec": runs[run_id].to_dict(), "best-during-training": 1.0, "final": 1.0,
                      "train": {"eval_means": [1.0], "episode_returns": [], "total_steps": 1}}
            atomic_write_json(result_path("table-4.2.1", "full", run_id, tmp_path), result)

    paper_rows = [r for r in spec.rows if r not in spec.added_rows]
    write([r for row in paper_rows for c in spec.columns for r in spec.cell_runs(row, c, "full")])
    assert report.available_budget("table-4.2.1", tmp_path) == "full"
    df = report.table("table-4.2.1", results_dir=tmp_path)
    assert (df.budget == "full").all()
    assert (df[df.row.isin(spec.added_rows)].n == 0).all() and (df[df.row.isin(paper_rows)].n == 5).all()
    write(spec.cell_runs("ppo-separate", "Acrobot-v1", "full"))
    line = report.table("table-4.2.1", "full", tmp_path).query("row == 'ppo-separate' and column == 'Acrobot-v1'")
    assert (line.n == 5).all() and (line.ours_mean == 1.0).all()
