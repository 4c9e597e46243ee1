"""The runner: one JSON per run, resume, interruption, budgets, and processes sharing a sweep."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from cnaplib import __version__, experiments
from cnaplib.experiments import current_budget, reproduce
from cnaplib.experiments.provenance import code_identity
from cnaplib.experiments.store import try_claim
from cnaplib.io import read_json
from toy_experiment import files, toy  # noqa: F401 (pytest fixture)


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
    assert r["code"] == code_identity() and len(r["code"]["fingerprint"]) == 64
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
# Several processes, one sweep
# --------------------------------------------------------------------------------------------


def test_a_run_claimed_by_a_live_process_is_left_to_it(tmp_path, toy):
    t = toy()
    claim = try_claim(tmp_path / "quick" / "toy" / "x1.json")  # as another process would
    try:
        summary = reproduce("toy", "quick", tmp_path, progress=False)
    finally:
        claim.release()
    assert t.calls == ["x0", "x2"] and summary.claimed_elsewhere == {"x1": os.getpid()}
    assert files(tmp_path / "quick" / "toy") == ["x0.json", "x2.json"]  # and the lock is gone


def test_a_dead_owners_lock_is_taken_over(tmp_path, toy):
    folder = tmp_path / "quick" / "toy"
    folder.mkdir(parents=True)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (folder / "x1.lock").write_text(dead.stdout)  # a process that died holding x1: no flock remains
    t = toy()
    summary = reproduce("toy", "quick", tmp_path, progress=False)
    assert t.calls == ["x0", "x1", "x2"] and summary.claimed_elsewhere == {}
    assert files(folder) == ["x0.json", "x1.json", "x2.json"]


SWEEP = textwrap.dedent('''
    import os, sys, time
    from cnaplib.experiments import EXPERIMENTS, Experiment, RunSpec, reproduce

    log = sys.argv[2]

    def runs(budget):
        return [RunSpec("sweep", f"r{i}", {"i": i}) for i in range(12)]

    def execute(run):
        with open(log, "a") as f:  # O_APPEND: one line per execution, from either process
            f.write(f"{run.run_id} {os.getpid()}\\n")
        time.sleep(0.15)
        return {"value": run.params["i"]}

    EXPERIMENTS["sweep"] = Experiment("sweep", (), runs, execute, result_keys=("value",))
    s = reproduce("sweep", "quick", sys.argv[1], progress=False)
    print(len(s.executed), len(s.skipped), len(s.claimed_elsewhere))
''')


def test_two_concurrent_processes_share_one_sweep_and_repeat_no_run(tmp_path):
    script, log = tmp_path / "sweep.py", tmp_path / "executions.log"
    script.write_text(SWEEP)
    procs = [subprocess.Popen([sys.executable, str(script), str(tmp_path / "results"), str(log)], stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=120)[0].split() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    executed = [line.split()[0] for line in log.read_text().splitlines()]
    assert sorted(executed) == sorted(f"r{i}" for i in range(12))  # every run once, none twice
    assert sum(int(o[0]) for o in outs) == 12
    assert len({line.split()[1] for line in log.read_text().splitlines()}) == 2  # both did work
    folder = tmp_path / "results" / "quick" / "sweep"
    assert files(folder) == sorted(f"r{i}.json" for i in range(12))
