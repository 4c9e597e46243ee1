"""The more-seeds experiment: the source experiments' own runs at other seeds, and the extra-seed claims."""

from __future__ import annotations

import numpy as np
import pytest

from cnaplib import report, stats, verdicts
from cnaplib.experiments import more_seeds, result_path, runs_of, table_4_2_1
from cnaplib.experiments.registry import RunSpec
from cnaplib.io import atomic_write_json


@pytest.mark.parametrize("budget", ["quick", "full"])
def test_runs_are_the_sources_runs_at_the_extra_seeds(budget):
    runs = runs_of("more-seeds", budget)
    assert len(runs) == sum(len(rows) * len(columns) for _, rows, columns in more_seeds.CELLS) * len(more_seeds.EXTRA_SEEDS[budget])
    for source, rows, columns in more_seeds.CELLS:
        own_seeds = {r.params["seed"] for r in runs_of(source, budget)}
        assert own_seeds.isdisjoint(more_seeds.EXTRA_SEEDS[budget])  # new seeds, not repeats
        at_extra = {r.run_id: r for r in more_seeds._source_runs(source, budget, more_seeds.EXTRA_SEEDS[budget])}
        mine = [r for r in runs if r.params["source"] == source]
        assert {(r.params["row"] if "row" in r.params else r.params["agent"], r.params["column"]) for r in mine} == \
            {(row, column) for row in rows for column in columns}
        for run in mine:
            source_id = run.run_id[len(source) + 1:]
            assert run.run_id == more_seeds.run_id(source, run.params.get("row", run.params["agent"]), run.params["column"],
                                                   run.params["seed"])
            assert {k: v for k, v in run.params.items() if k != "source"} == at_extra[source_id].params


def test_execute_hands_the_source_its_own_spec(monkeypatch):
    run = runs_of("more-seeds", "quick")[0]
    seen = []

    class Source:
        def execute(self, spec: RunSpec) -> dict:
            seen.append(spec)
            return {"final": 1.0}

    monkeypatch.setattr(more_seeds, "get_experiment", lambda name: Source())
    assert more_seeds._execute(run) == {"final": 1.0}
    (spec,) = seen
    assert spec.experiment == run.params["source"] and run.run_id == f"{spec.experiment}-{spec.run_id}"
    assert "source" not in spec.params and spec.params["seed"] == run.params["seed"]


def _write(experiment: str, run: RunSpec, value: float, root) -> None:
    result = {"spec": run.to_dict(), "best-during-training": value, "final": value,
              "train": {"eval_means": [value], "episode_returns": [], "total_steps": 1}}
    atomic_write_json(result_path(experiment, "quick", run.run_id, root), result)


def test_extra_seeds_settle_a_claim_five_leave_open(tmp_path, monkeypatch):
    monkeypatch.setitem(table_4_2_1.SEEDS, "quick", (0, 1, 2, 3, 4))
    monkeypatch.setitem(more_seeds.EXTRA_SEEDS, "quick", tuple(range(5, 15)))
    base = {r.run_id: r for r in runs_of("table-4.2.1", "quick")}
    extra = {r.run_id: r for r in runs_of("more-seeds", "quick")}
    rng = np.random.default_rng(1)
    ppo = -480 + rng.normal(0, 5, 15)
    xlvin = -480 + 230 + rng.normal(0, 150, 15)  # a gain of about the dissertation's 214, widely spread
    xlvin[:5] = [-490.0, -100.0, -485.0, -150.0, -480.0]  # five seeds that leave it open
    for row, values in (("ppo", ppo), ("xlvin-r", xlvin)):
        for seed, value in enumerate(values):
            if seed < 5:
                _write("table-4.2.1", base[f"{row}-Acrobot-v1-seed{seed}"], float(value), tmp_path)
            else:
                _write("more-seeds", extra[more_seeds.run_id("table-4.2.1", row, "Acrobot-v1", seed)], float(value), tmp_path)

    spec = report.get_table("table-4.2.1-more-seeds")
    assert spec.extends == "table-4.2.1" and len(spec.cell_runs("xlvin-r", "Acrobot-v1", "quick")) == 15
    df = verdicts.verdicts(results_dir=tmp_path)
    claim = (df.row == "xlvin-r") & (df.column == "Acrobot-v1") & df.protocol.str.endswith("final")
    five = df[claim & (df.protocol == "final")].iloc[0]
    fifteen = df[claim & (df.protocol == verdicts.EXTRA_SEEDS_LABEL + "final")].iloc[0]
    assert five.n == 5 and five.verdict == "inconclusive" and not five.extra_seeds
    assert fifteen.n == 15 and fifteen.extra_seeds and fifteen.table == "table-4.2.1-more-seeds"
    assert fifteen.ours == pytest.approx(xlvin.mean() - ppo.mean())
    assert (fifteen.ci_low, fifteen.ci_high) == pytest.approx(stats.mean_difference_ci(xlvin, ppo))
    assert fifteen.verdict == "reproduced"
    # the repeat is listed, not counted; every verdict still sums to the claims once
    assert verdicts.counts(df).sum() == (~df.extra_seeds.astype(bool)).sum()
    assert verdicts.counts(df, extra_seeds=True).sum() == len(df)
    assert "not counted" in verdicts.format_verdicts(df)
    # another protocol's gain is evidence for a failing claim; more seeds of the same one are not
    assert all(name.endswith("-as-coded") or name == "table-4.2.1"
               for name, _ in verdicts._variants("table-4.2.1", extra_seeds=False))
