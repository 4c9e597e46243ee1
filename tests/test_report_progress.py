"""`report progress`: how far a sweep has come, counted from the results store itself."""

from __future__ import annotations

import json
import math
import subprocess

import pytest

from cnaplib.__main__ import main
from cnaplib.experiments import EXPERIMENTS, Experiment, RunSpec, reproduce, result_path
from cnaplib.experiments.store import lock_path, try_claim
from cnaplib.report import PROGRESS_COLUMNS, format_progress, progress, run_seconds


def _runs(budget):
    return [RunSpec("seeded", f"{row}-seed{s}", {"row": row, "seed": s}) for row in ("a", "b") for s in range(3)]


@pytest.fixture
def seeded(monkeypatch):
    monkeypatch.setitem(EXPERIMENTS, "seeded", Experiment("seeded", (), _runs, lambda run: {"per_item": [run.params["seed"]]},
                                                          result_keys=("per_item",)))


def _dead_pid() -> int:
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid  # reaped: no process has it now


def test_progress_counts_finished_running_and_left_per_setting(tmp_path, seeded):
    reproduce("seeded", "quick", tmp_path, progress=False, run_ids=["a-seed0", "a-seed1"])
    claim = try_claim(result_path("seeded", "quick", "a-seed2", tmp_path))  # a live claimant: this process
    stale = lock_path(result_path("seeded", "quick", "b-seed0", tmp_path))
    stale.write_text(f"{_dead_pid()}\n")  # a lock its process did not remove: not running
    stale.with_suffix(".ckpt").write_bytes(b"")  # ... and it left a checkpoint to resume from
    try:
        df = progress("quick", tmp_path, names=["seeded"])
    finally:
        claim.release()
    assert list(df.columns) == PROGRESS_COLUMNS
    a, b = (df[df["setting"] == s].iloc[0] for s in ("a", "b"))
    seconds = [json.loads(result_path("seeded", "quick", f"a-seed{s}", tmp_path).read_text())["wall_seconds"] for s in (0, 1)]
    assert (a["runs"], a["done"], a["running"], a["current_code"]) == (3, 2, 1, 2)
    assert a["run_seconds"] == pytest.approx(sum(seconds))
    assert a["left_seconds"] == pytest.approx(sum(seconds) / 2)  # one run left, at the mean of the two
    assert (b["done"], b["running"], b["resumable"], a["resumable"]) == (0, 0, 1, 0)
    assert b["left_seconds"] != b["left_seconds"]  # NaN: nothing to time setting b by
    text = format_progress(df)
    assert "1 runs of settings not timed yet" not in text and "3 runs of settings not timed yet" in text
    rows = {line.split()[0]: line.split()[1:] for line in text.split("seeded: ")[1].splitlines()[1:3]}
    assert rows["a"][:3] == ["2/3", "1", "0"] and rows["b"] == ["0/3", "0", "1", "?", "?"]


def test_a_resumed_run_is_timed_over_all_its_processes(tmp_path, seeded):
    assert run_seconds({"wall_seconds": 63.4, "train_seconds": 4010.9}) == 4010.9  # resumed near its end
    assert run_seconds({"wall_seconds": 90.0, "train_seconds": 80.0}) == 90.0  # a run of one process
    assert run_seconds({"wall_seconds": 5}) == 5.0
    assert math.isnan(run_seconds({"train_seconds": None})) and math.isnan(run_seconds({}))  # nothing to time it by
    reproduce("seeded", "quick", tmp_path, progress=False, run_ids=["a-seed0"])
    path = result_path("seeded", "quick", "a-seed0", tmp_path)
    result = json.loads(path.read_text())
    path.write_text(json.dumps({**result, "train_seconds": 1000.0}))
    a = progress("quick", tmp_path, names=["seeded"]).set_index("setting").loc["a"]
    assert a["mean_run_seconds"] == 1000.0 and a["left_seconds"] == 2000.0


def test_a_finished_sweep_has_nothing_left_and_unstarted_ones_are_listed(tmp_path, seeded):
    reproduce("seeded", "quick", tmp_path, progress=False)
    df = progress("quick", tmp_path, names=["seeded", "table-4.1"])
    done = df[df["experiment"] == "seeded"]
    assert done["done"].sum() == done["runs"].sum() == 6 and done["left_seconds"].sum() == 0
    text = format_progress(df)
    seeded_line = next(line for line in text.splitlines() if line.startswith("seeded"))
    assert seeded_line.split()[1:3] == ["6", "6"] and seeded_line.rstrip().endswith("-")
    assert "no result yet and none running: table-4.1" in text
    assert "seeded:" not in text  # no per-setting lines for a finished experiment


def test_report_progress_on_the_command_line(tmp_path, seeded, capsys):
    reproduce("seeded", "quick", tmp_path, progress=False, run_ids=["b-seed1"])
    assert main(["report", "progress", "--budget", "quick", "--results-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "progress of the quick budget" in out and "seeded:" in out
    assert main(["report", "progress", "--budget", "quick", "--results-dir", str(tmp_path), "--csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == ",".join(PROGRESS_COLUMNS)
    assert any(line.startswith("seeded,b,3,1,0,0,1,") for line in lines)
    with pytest.raises(SystemExit):
        main(["report", "progress", "--intervals", "--results-dir", str(tmp_path)])
    assert "'report progress' counts runs" in capsys.readouterr().err


def test_the_view_for_people_shows_durations_and_done_as_a_fraction(tmp_path, seeded):
    from cnaplib.report import progress_view

    reproduce("seeded", "quick", tmp_path, progress=False, run_ids=["a-seed0", "a-seed1", "a-seed2", "b-seed0"])
    view = progress_view(progress("quick", tmp_path, names=["seeded"]))
    assert list(view.index) == [("seeded", "a"), ("seeded", "b")]
    assert view.loc[("seeded", "a"), "done"] == "3/3" and view.loc[("seeded", "a"), "left"] == "-"
    assert view.loc[("seeded", "b"), "done"] == "1/3" and view.loc[("seeded", "b"), "left"].endswith(" s")
