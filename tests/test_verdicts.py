"""cnaplib.verdicts and `report verdicts` / `report NAME --intervals`: rules, synthetic stores, CSV headers."""

from __future__ import annotations

import io
import math
from contextlib import redirect_stdout

import numpy as np
import pandas as pd
import pytest

from cnaplib import report, stats, verdicts
from cnaplib.__main__ import main
from cnaplib.experiments import result_path, runs_of
from cnaplib.io import atomic_write_json
from cnaplib.paper import PAPER

HEADER = "claim,source,paper,ours,ci_low,ci_high,n,verdict,protocol,budget"
INTERVAL_HEADER = "row,column,metric,ours_mean,ours_std,ours_iqm,iqm_ci_low,iqm_ci_high,mean_ci_low,mean_ci_high,n,paper_mean,budget"


def _cli(argv) -> str:
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(argv) == 0
    return out.getvalue()


def test_value_rule():
    assert verdicts.value_verdict(97.5, 98.5, 98.1, 1.0) == "reproduced"
    assert verdicts.value_verdict(96.0, 96.9, 98.1, 1.0) == "not reproduced"  # below the band [97.1, 99.1]
    assert verdicts.value_verdict(99.2, 99.9, 98.1, 1.0) == "not reproduced"  # above it
    assert verdicts.value_verdict(90.0, 99.0, 98.1, 1.0) == "inconclusive"  # overlaps, but 9 > 4 points wide
    assert verdicts.value_verdict(math.nan, math.nan, 98.1, 1.0) == "inconclusive"


def test_comparison_rule():
    assert verdicts.comparison_verdict(5.0, 120.0, 100.0) == "reproduced"
    assert verdicts.comparison_verdict(-10.0, 40.0, 100.0) == "not reproduced"  # even half the gain is ruled out
    assert verdicts.comparison_verdict(0.01, 0.05, 68.0) == "not reproduced"  # positive, but a different result
    assert verdicts.comparison_verdict(-10.0, 60.0, 100.0) == "inconclusive"
    assert verdicts.comparison_verdict(math.nan, math.nan, 100.0) == "inconclusive"


def test_empty_store_every_claim_inconclusive_with_the_exact_header(tmp_path):
    text = _cli(["report", "verdicts", "--csv", "--results-dir", str(tmp_path)])
    assert text.splitlines()[0] == HEADER
    df = pd.read_csv(io.StringIO(text))
    assert (df.verdict == "inconclusive").all() and (df.n == 0).all() and df.ours.isna().all()
    assert set(df.budget) == {"quick"}
    # one accuracy claim per published cell of Tables 4.1.x, two R² claims, every curve claim
    assert (df.source.str.startswith("Table 4.1")).sum() == sum(
        1 for t in ("table-4.1.1", "table-4.1.2", "table-4.1.3") for k in PAPER[t] if k[2] == "accuracy")
    assert (df.source == "Figure 4.2.2").sum() == 2
    assert {"best-during-training", "final"} <= set(df.protocol)
    # Table 4.3.2's 10 bins and 4.3.3's 1 step are Table 4.3.1's runs: listed once
    assert not df.claim.str.contains("10 bins|1 step").any()


@pytest.fixture()
def seed_store(tmp_path, monkeypatch):
    """Table 4.2.1 at quick budget with 5 seeds and hand-chosen per-seed rewards."""
    from cnaplib.experiments import table_4_2_1

    monkeypatch.setitem(table_4_2_1.SEEDS, "quick", (0, 1, 2, 3, 4))
    rng = np.random.default_rng(0)
    cells = {  # (row, env) -> per-seed best-during-training
        ("ppo", "CartPole-v1"): 94 + rng.normal(0, 2, 5),
        ("xlvin-r", "CartPole-v1"): 199 + rng.normal(0, 1, 5),  # gain ~105, paper 105.5: reproduced
        ("xlvin-b", "CartPole-v1"): 94 + rng.normal(0, 2, 5),  # gain ~0, paper 92: not reproduced
        ("ppo", "Acrobot-v1"): -480 + rng.normal(0, 5, 5),
        ("xlvin-r", "Acrobot-v1"): np.array([-500.0, -100.0, -480.0, -150.0, -490.0]),  # spread: inconclusive
    }
    _write_table_4_2_1(tmp_path, cells)
    return tmp_path, cells


def _write_table_4_2_1(root, cells) -> None:
    """Quick-budget Table 4.2.1 results under ``root``: per (row, env), one value per seed as both metrics."""
    runs = {r.run_id: r for r in runs_of("table-4.2.1", "quick")}
    for (row, env), values in cells.items():
        for seed, value in enumerate(values):
            run = runs[f"{row}-{env}-seed{seed}"]
            result = {"spec": run.to_dict(), "best-during-training": float(value), "final": float(value),
                      "train": {"eval_means": [float(value)], "episode_returns": [], "total_steps": 1}}
            atomic_write_json(result_path("table-4.2.1", "quick", run.run_id, root), result)


def test_synthetic_comparisons_get_the_known_verdicts(seed_store):
    root, cells = seed_store
    df = verdicts.verdicts(results_dir=root)
    assert list(df.columns[:10]) == verdicts.CSV_COLUMNS
    mine = df[(df.source == "Table 4.2.1") & (df.protocol == "best-during-training")].set_index(["row", "column"])
    assert mine.loc[("xlvin-r", "CartPole-v1"), "verdict"] == "reproduced"
    assert mine.loc[("xlvin-b", "CartPole-v1"), "verdict"] == "not reproduced"
    assert mine.loc[("xlvin-r", "Acrobot-v1"), "verdict"] == "inconclusive"
    assert mine.loc[("xlvin-b", "Acrobot-v1"), "verdict"] == "inconclusive"  # no results
    assert mine.loc[("xlvin-b", "Acrobot-v1"), "n"] == 0
    line = mine.loc[("xlvin-r", "CartPole-v1")]
    x, y = cells[("xlvin-r", "CartPole-v1")], cells[("ppo", "CartPole-v1")]
    assert line.ours == pytest.approx(x.mean() - y.mean())
    assert (line.ci_low, line.ci_high) == pytest.approx(stats.mean_difference_ci(x, y))
    assert line.poi == 1.0 and line.n == 5 and line.budget == "quick"
    paper = PAPER["table-4.2.1"]
    assert line.paper == pytest.approx(paper[("xlvin-r", "CartPole-v1", "best-during-training")][0]
                                       - paper[("ppo", "CartPole-v1", "best-during-training")][0])
    c = verdicts.counts(df)
    assert list(c.index) == list(verdicts.VERDICTS) and c.sum() == (~df.extra_seeds).sum()


def test_paired_interval_by_hand():
    # differences 1, 2, 3, 4: mean 2.5, sd sqrt(5/3), t(0.975, 3 dof) = 3.182446
    low, high = verdicts.paired_interval([0, 0, 0, 0], [1, 2, 3, 4])
    half = 3.182446305284263 * math.sqrt(5 / 3) / 2
    assert (low, high) == pytest.approx((2.5 - half, 2.5 + half))
    assert verdicts.paired_interval([1.0, 5.0], [1.5, 5.5]) == (0.5, 0.5)  # every item moved by the same amount
    with pytest.raises(ValueError, match="same length"):
        verdicts.paired_interval([1, 2, 3], [1, 2])


def test_compare_stores_sets_claims_and_cells_side_by_side(seed_store, tmp_path_factory):
    root, cells = seed_store
    other = tmp_path_factory.mktemp("other")
    moved = dict(cells)
    moved[("xlvin-r", "CartPole-v1")] = cells[("ppo", "CartPole-v1")] + 1.0  # the gain is gone: not reproduced there
    moved[("ppo", "Acrobot-v1")] = cells[("ppo", "Acrobot-v1")] + np.array([0.0, 0.0, 0.0, 0.0, 1e-3])  # not bit for bit
    del moved[("xlvin-b", "CartPole-v1")]  # a cell the other store lacks
    _write_table_4_2_1(other, moved)
    claims, shared = verdicts.compare_stores(other, "quick", root)
    assert list(claims.columns) == verdicts.COMPARE_COLUMNS and list(shared.columns) == verdicts.CELL_COLUMNS
    assert (claims.n_other > 0).all()  # only claims the other store can judge
    mine = claims[(claims.source == "Table 4.2.1") & (claims.protocol == "best-during-training")].set_index("claim")
    xlvin_r = mine.loc[mine.index.str.startswith("XLVIN-R") & mine.index.str.contains("CartPole")].iloc[0]
    assert (xlvin_r.verdict_here, xlvin_r.verdict_other, xlvin_r.agree) == ("reproduced", "not reproduced", False)
    assert not (claims.claim.str.startswith("XLVIN-B") & claims.claim.str.contains("CartPole")).any()  # not there
    by = shared[shared.metric == "best-during-training"].set_index(["row", "column"])
    assert ("xlvin-b", "CartPole-v1") not in by.index
    same = by.loc[("ppo", "CartPole-v1")]
    assert same.identical and not same.apart and same.difference == 0 and same.n == 5
    nudged = by.loc[("ppo", "Acrobot-v1")]
    assert not nudged.identical and nudged.difference == pytest.approx(2e-4) and nudged.low < 0 < nudged.high
    gone = by.loc[("xlvin-r", "CartPole-v1")]
    expected = verdicts.paired_interval(cells[("xlvin-r", "CartPole-v1")], moved[("xlvin-r", "CartPole-v1")])
    assert gone.apart and (gone.low, gone.high) == pytest.approx(expected)
    drawn = claims[(claims.kind == "comparison") & claims.here.notna() & claims.other.notna()]
    fig = verdicts.plot_comparison(claims)
    assert len(fig.axes) == 1  # comparisons only: no accuracy or R² claim in these stores
    assert fig.axes[0].get_title() == f"{len(drawn)} claims, {int(drawn.agree.sum())} with the same verdict"
    text = _cli(["report", "compare", "--budget", "quick", "--results-dir", str(root), "--other", str(other)])
    assert f"{len(claims)} claims judged in both stores: {int(claims.agree.sum())} with the same verdict" in text
    assert f"{len(shared)} cells in both stores: {int(shared.identical.sum())} identical bit for bit" in text
    csv = _cli(["report", "compare", "--csv", "--budget", "quick", "--results-dir", str(root), "--other", str(other)])
    assert csv.splitlines()[0] == "# claims" and csv.splitlines()[1] == ",".join(verdicts.COMPARE_COLUMNS)


@pytest.mark.parametrize("argv, message", [
    (["report", "compare"], "needs --other DIR"),
    (["report", "verdicts", "--other", "."], "--other goes with 'report compare'"),
    (["report", "compare", "--other", "/no/such/folder"], "is not a folder"),
])
def test_report_compare_refuses_bad_input(argv, message, capsys):
    with pytest.raises(SystemExit):
        main(argv)
    assert message in capsys.readouterr().err


def test_reason_of_a_not_reproduced_claim_is_computed_from_results(seed_store):
    root, cells = seed_store
    df = verdicts.verdicts(results_dir=root)
    reasons = verdicts.reasons(df, root)
    assert len(reasons) == (df.verdict == "not reproduced").sum() > 0
    line = df[(df.row == "xlvin-b") & (df.column == "CartPole-v1") & (df.protocol == "best-during-training")].iloc[0]
    reason, evidence = verdicts.likely_reason(line, df, root)
    assert reason.startswith("budget")  # the synthetic store is quick only
    assert evidence["ours_agent"] == pytest.approx(cells[("xlvin-b", "CartPole-v1")].mean())
    # the shortfall splits exactly into the agent's and the baseline's parts
    agent_part = evidence["paper_agent"] - evidence["ours_agent"]
    base_part = evidence["ours_baseline"] - evidence["paper_baseline"]
    assert agent_part + base_part == pytest.approx(evidence["shortfall"])


def test_accuracy_claims_from_a_synthetic_table_4_1(tmp_path):
    runs = {r.run_id: r for r in runs_of("table-4.1", "quick")}
    paper = PAPER["table-4.1.1"][("erdos-renyi", "20x5", "accuracy")][0]
    for run_id, accuracy in (("erdos-renyi-20x5", paper), ("barabasi-albert-20x5", 80.0)):
        values = accuracy + np.tile([-0.5, 0.5], 20)
        result = {"spec": runs[run_id].to_dict(), "per_graph": {"mse": [0.1] * 40, "accuracy": values.tolist(),
                                                                "reward-greedy-accuracy": [50.0] * 40, "n_iterations": [5] * 40}}
        atomic_write_json(result_path("table-4.1", "quick", run_id, tmp_path), result)
    df = verdicts.verdicts(results_dir=tmp_path)
    acc = df[df.kind == "accuracy"].set_index(["table", "row", "column"])
    assert acc.loc[("table-4.1.1", "erdos-renyi", "20x5"), "verdict"] == "reproduced"
    assert acc.loc[("table-4.1.1", "barabasi-albert", "20x5"), "verdict"] == "not reproduced"
    assert acc.loc[("table-4.1.1", "erdos-renyi", "20x5"), "n"] == 40
    assert acc.loc[("table-4.1.2", "star", "20x5"), "verdict"] == "inconclusive"
    data = verdicts.normalised(df)
    assert len(data) == 2  # the two cells with results; no other claim has an estimate
    ours = data[data.label.str.contains("Erdős–Rényi 20x5")].iloc[0]
    assert ours.ours == pytest.approx(0.0) and ours.ci_low < 0 < ours.ci_high


def test_intervals_cli_and_values(seed_store):
    root, cells = seed_store
    text = _cli(["report", "table-4.2.1", "--intervals", "--csv", "--results-dir", str(root)])
    assert text.splitlines()[0] == INTERVAL_HEADER
    df = pd.read_csv(io.StringIO(text)).set_index(["row", "column", "metric"])
    line = df.loc[("xlvin-r", "CartPole-v1", "best-during-training")]
    x = cells[("xlvin-r", "CartPole-v1")]
    assert line.ours_iqm == pytest.approx(stats.iqm(x), rel=1e-5)
    assert line.iqm_ci_low <= line.ours_iqm <= line.iqm_ci_high
    assert (line.mean_ci_low, line.mean_ci_high) == pytest.approx(stats.bootstrap_ci(x, "mean"), rel=1e-5)
    empty = df.loc[("xlvin-b", "Acrobot-v1", "final")]
    assert empty.n == 0 and math.isnan(empty.ours_iqm)
    assert "IQM [95% CI]" in _cli(["report", "table-4.2.1", "--intervals", "--results-dir", str(root)])
    assert list(report.intervals("table-4.2.1", results_dir=root).columns) == report.INTERVAL_COLUMNS


def test_a_final_claim_that_best_during_training_rescues_is_blamed_on_selection(tmp_path):
    """Full budget: XLVIN-R's best evaluations gain what the dissertation says, its final policies nothing."""
    runs = {r.run_id: r for r in runs_of("table-4.2.1", "full")}
    rng = np.random.default_rng(1)
    for row, best in (("ppo", 94.0), ("xlvin-r", 199.0)):
        for seed in range(5):
            run = runs[f"{row}-CartPole-v1-seed{seed}"]
            result = {"spec": run.to_dict(), "best-during-training": best + rng.normal(), "final": 94.0 + rng.normal(),
                      "train": {"eval_means": [best], "episode_returns": [], "total_steps": 1}}
            atomic_write_json(result_path("table-4.2.1", "full", run.run_id, tmp_path), result)
    df = verdicts.verdicts(results_dir=tmp_path)
    mine = df[(df.source == "Table 4.2.1") & (df.row == "xlvin-r") & (df.column == "CartPole-v1")
              & ~df.protocol.str.contains("as-coded")].set_index("protocol")
    assert (mine.budget == "full").all()
    assert mine.loc["best-during-training", "verdict"] == "reproduced"
    assert mine.loc["final", "verdict"] == "not reproduced"
    reason, evidence = verdicts.likely_reason(mine.loc["final"], df, tmp_path)
    assert reason.startswith("selection on test episodes")
    assert evidence["gain_best_during_training"] == pytest.approx(mine.loc["best-during-training", "ours"])


def test_a_variant_table_in_report_tables_adds_its_protocol(tmp_path, monkeypatch):
    monkeypatch.setitem(report.TABLES, "table-4.2.1-alt", report.TABLES["table-4.2.1"])
    df = verdicts.verdicts(results_dir=tmp_path)
    alt = df[df.protocol.str.startswith("alt ")]
    # two agents x three published environments x two metrics, all without results
    assert len(alt) == 12 and set(alt.source) == {"Table 4.2.1"} and (alt.verdict == "inconclusive").all()
    assert not df.row.str.endswith("-separate", na=False).any()  # rows of ours make no claims


def test_a_curve_claim_takes_the_full_budget_once_each_arm_has_two_seeds(tmp_path):
    """Three full seeds of PPO and Manual-Gaussian on Humanoid: judged on them; one Reuse-Policy seed:
    not yet (the quick budget, which has no results here)."""
    from cnaplib.experiments.store import write_result

    kept = {"ppo": (0, 1, 2), "manual-gaussian": (0, 1, 2), "reuse-policy": (0,)}
    for run in runs_of("figure-4.4.4", "full"):
        p = run.params
        if p["env"] != "Humanoid-v5" or p["seed"] not in kept.get(p["row"], ()):
            continue
        final = 500.0 + 10.0 * p["seed"] + (50.0 if p["row"] == "manual-gaussian" else 0.0)
        record = {"spec": run.to_dict(), "final": final, "best-during-training": final,
                  "curve": {"steps": [2048], "mean_return": [final]}, "train": {"episode_returns": [final]}}
        write_result(result_path("figure-4.4.4", "full", run.run_id, tmp_path), record)
    df = verdicts.verdicts(results_dir=tmp_path)
    humanoid = df[(df.kind == "curve") & (df.column == "Humanoid-v5")].set_index("row")
    mg = humanoid.loc["manual-gaussian"]
    assert (mg.budget, mg.n) == ("full", 3) and mg.ours == pytest.approx(50.0)
    assert mg.verdict == "reproduced" and mg.ci_low > 0  # +50 against a spread of 10 a seed in each arm
    reuse = humanoid.loc["reuse-policy"]
    assert (reuse.budget, reuse.n, reuse.verdict) == ("quick", 0, "inconclusive")  # one full seed: no interval
    assert verdicts.MIN_FULL_SEEDS == 2
