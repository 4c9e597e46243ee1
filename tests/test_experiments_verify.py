"""verify: rerun stored runs at the current code and compare bit for bit; provenance of results."""

from __future__ import annotations

import json

import pytest

from cnaplib import report
from cnaplib.__main__ import main
from cnaplib.code_report import code_summary, describe, describe_machines, latest_verification, machine_counts
from cnaplib.experiments import EXPERIMENTS, Experiment, RunSpec, load_results, reproduce, verify
from cnaplib.experiments.provenance import PRESENTATION, code_identity, source_fingerprint
from cnaplib.experiments.verify import (RUN_COLUMNS, compare_stored_runs, first_difference, key_changes, moved_numbers,
                                       verification_log)
from cnaplib.io import read_json
from fixtures_table_4_1 import small_table_4_1, tiny_executor  # noqa: F401 (pytest fixtures)
from toy_experiment import toy  # noqa: F401 (pytest fixture)


def test_first_difference_names_the_key_and_ignores_only_times_and_provenance():
    stored = {"spec": {"run_id": "a"}, "wall_seconds": 1.0, "code": {"commit": "x"}, "train": {"curve": [1.0, 2.0], "wall_time_s": 3.0}}
    fresh = {"spec": {"run_id": "a"}, "wall_seconds": 9.0, "code": {"commit": "y"}, "train": {"curve": [1.0, 2.0], "wall_time_s": 4.0}}
    assert first_difference(stored, fresh) is None
    fresh["train"]["curve"][1] = 2.0000000000000004  # one ulp: bit for bit means bit for bit
    assert first_difference(stored, fresh) == "train.curve[1]"
    assert first_difference({"a": [1, 2]}, {"a": [1]}) == "a (length 2 vs 1)"
    assert first_difference({"a": float("nan")}, {"a": float("nan")}) is None
    assert first_difference({"a": 1}, {"a": 1.0}) == "a"  # an int became a float
    assert first_difference({"a": 1}, {"a": 1, "b": 1}) is None  # a new key is no value that differs
    assert key_changes({"a": 1, "t": {"x": 1}}, {"b": 1, "t": {"x": 1, "y": 2}}) == ["-a", "+b", "+t.y"]


def test_moved_numbers_are_the_headline_numbers_a_rerun_changed():
    stored = {"final": 609.8, "best": 615.0, "n": 3, "ok": True, "nan": float("nan"), "curve": [1.0],
              "train_seconds": 10.0, "wall_seconds": 1.0, "only_stored": 1.0}
    fresh = {"final": 640.1, "best": 615.0, "n": 4, "ok": False, "nan": float("nan"), "curve": [2.0],
             "train_seconds": 20.0, "wall_seconds": 2.0}
    # times, flags, lists, equal values (NaN equals NaN) and one-sided keys are no moved headline
    assert moved_numbers(stored, fresh) == {"final": [609.8, 640.1], "n": [3, 4]}
    assert moved_numbers(stored, stored) == {}


def test_verify_finds_identical_reruns_and_logs_them(tmp_path, toy):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    outcomes = verify("toy", 2, "quick", tmp_path, seed=0, progress=False)
    assert len(outcomes) == 2 and all(o.identical for o in outcomes)
    assert all(o.stored_code == code_identity() for o in outcomes)
    (entry,) = verification_log("toy", "quick", tmp_path)
    assert entry["code"] == code_identity() and [o["run_id"] for o in entry["outcomes"]] == [o.run_id for o in outcomes]


def test_verify_finds_a_changed_result(tmp_path, toy):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    path = tmp_path / "quick" / "toy" / "x2.json"
    result = read_json(path)
    result["per_item"] = [5]  # the code now gives 4
    path.write_text(json.dumps(result))
    (outcome,) = verify("toy", 1, "quick", tmp_path, runs="x2", progress=False)
    assert not outcome.identical and outcome.first_difference == "per_item[0]"
    assert (outcome.stored_value, outcome.fresh_value) == (5, 4)
    assert outcome.moved == {}  # the toy's one number sits in a list
    (entry,) = verification_log("toy", "quick", tmp_path)
    assert entry["outcomes"][0]["moved"] == {}


def test_compare_stored_runs_counts_the_runs_two_stores_share_bit_for_bit(tmp_path, toy):
    toy()
    here, other = tmp_path / "here", tmp_path / "other"
    reproduce("toy", "quick", here, progress=False)
    reproduce("toy", "quick", other, progress=False)
    changed = other / "quick" / "toy" / "x1.json"
    result = read_json(changed)
    result["per_item"] = [1.0000000000000002]  # one ulp from 1
    changed.write_text(json.dumps(result))
    (other / "quick" / "toy" / "x2.json").unlink()  # a run only one store holds is not compared
    runs = compare_stored_runs(other, "quick", here, names=["toy"])
    assert list(runs.columns) == RUN_COLUMNS and list(runs.run_id) == ["x0", "x1"]
    assert list(runs.identical) == [True, False] and list(runs.first_difference) == [None, "per_item[0]"]
    assert set(runs.experiment) == {"toy"}


def test_verify_cli_prints_per_run_and_exits_1_on_a_difference(tmp_path, toy, capsys):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    assert main(["verify", "toy", "--sample", "3", "--budget", "quick", "--results-dir", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out.count(": identical") == 3 and "3 of 3 sampled runs reproduce bit for bit" in out
    path = tmp_path / "quick" / "toy" / "x0.json"
    result = read_json(path)
    result["per_item"] = [1]
    path.write_text(json.dumps(result))
    assert main(["verify", "toy", "--runs", "x0", "--budget", "quick", "--results-dir", str(tmp_path), "--quiet"]) == 1
    assert "x0: DIFFERENT at per_item[0]: stored 1, rerun 0" in capsys.readouterr().out


def test_verify_tells_new_keys_from_changed_values(tmp_path, toy, capsys):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    path = tmp_path / "quick" / "toy" / "x1.json"
    result = read_json(path)
    result["per_item"] = [1]
    result["old_key"] = 0  # written by code that recorded something else too
    path.write_text(json.dumps(result))
    (outcome,) = verify("toy", 1, "quick", tmp_path, runs="x1", progress=False)
    assert not outcome.identical and outcome.first_difference is None and outcome.key_changes == ["-old_key"]
    assert main(["verify", "toy", "--runs", "x1", "--budget", "quick", "--results-dir", str(tmp_path), "--quiet"]) == 1
    assert "x1: DIFFERENT keys, every value both hold identical (keys only in the rerun: -; only stored: old_key)" in capsys.readouterr().out


def _one_run(budget):
    return [RunSpec("headline", "x1", {"x": 1})]


def test_verify_cli_prints_how_far_a_differing_rerun_moved_the_headline(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(EXPERIMENTS, "headline", Experiment("headline", (), _one_run, lambda run: {"final": float(run.params["x"])},
                                                            result_keys=("final",)))
    reproduce("headline", "quick", tmp_path, progress=False)
    path = tmp_path / "quick" / "headline" / "x1.json"
    path.write_text(json.dumps({**read_json(path), "final": 1.5}))
    assert main(["verify", "headline", "--budget", "quick", "--results-dir", str(tmp_path), "--quiet"]) == 1
    assert "x1: DIFFERENT at final: stored 1.5, rerun 1.0; moved: final 1.5 -> 1" in capsys.readouterr().out
    assert verification_log("headline", "quick", tmp_path)[-1]["outcomes"][0]["moved"] == {"final": [1.5, 1.0]}


def test_verify_with_nothing_to_verify_is_a_usage_error(tmp_path, toy, capsys):
    toy()
    with pytest.raises(SystemExit) as e:
        main(["verify", "toy", "--budget", "quick", "--results-dir", str(tmp_path)])
    assert e.value.code == 2 and "no stored quick results" in capsys.readouterr().err
    with pytest.raises(ValueError, match="sample must be a positive integer, got 0"):
        verify("toy", 0, "quick", tmp_path)


def test_the_fingerprint_follows_the_computing_source_only(tmp_path):
    library = tmp_path / "lib"
    (library / "experiments").mkdir(parents=True)
    (library / "mdp.py").write_text("x = 1\n")
    (library / "report.py").write_text("y = 1\n")
    first = source_fingerprint(library)
    (library / "report.py").write_text("y = 2\n")  # presentation cannot change a number
    assert source_fingerprint(library) == first and "report.py" in PRESENTATION
    (library / "mdp.py").write_text("x = 2\n")
    assert source_fingerprint(library) != first


def test_report_marks_results_made_by_other_code(tmp_path, small_table_4_1):
    reproduce("table-4.1", "quick", tmp_path, progress=False, run_ids=["erdos-renyi-20x5", "barabasi-albert-20x5"])
    text = report.format_table(report.table("table-4.1.1", "quick", tmp_path))
    assert "code: all 2 results made by the current code" in text
    path = tmp_path / "quick" / "table-4.1" / "erdos-renyi-20x5.json"
    result = read_json(path)
    result["code"] = {"fingerprint": "0" * 64, "commit": "abcdef0123", "dirty": True}
    path.write_text(json.dumps(result))
    legacy = tmp_path / "quick" / "table-4.1" / "barabasi-albert-20x5.json"
    result = read_json(legacy)
    del result["code"]  # as results written before they recorded their code
    legacy.write_text(json.dumps(result))
    text = report.format_table(report.table("table-4.1.1", "quick", tmp_path))
    assert "1 by earlier code (commit abcdef0 with uncommitted changes)" in text
    assert "1 by earlier code that was not recorded" in text
    assert "python -m cnaplib verify table-4.1" in text


def test_describe_reports_the_latest_verification():
    summary = {"n": 5, "current": 0, "other": {"abc1234": 5}, "unrecorded": {}}
    entry = {"at": "2026-12-15T01:00:00+00:00", "outcomes": [{"identical": True}, {"identical": False, "first_difference": "final"}]}
    assert describe(summary, entry) == (
        "code: of 5 results, 5 by earlier code (commit abc1234); verify at the current code (2026-12-15): 1 of 2 sampled runs identical"
    )
    entry["outcomes"].append({"identical": False, "first_difference": None, "key_changes": ["+compiled_planning"]})
    assert describe(summary, entry).endswith("1 of 3 sampled runs identical (of the 2 that differ, 1 only in keys the earlier code did not record)")
    entry["outcomes"][1]["hardware"] = "unrecorded"  # as a stored run made before results recorded their arithmetic
    assert describe(summary, entry).endswith("only in keys the earlier code did not record) (1 differs from a stored run that "
                                             "did not record its machine's arithmetic: another kind of machine can explain that)")
    assert describe(code_summary({}, None)) == "code: no results"


def test_describe_names_the_kinds_of_machine_only_where_results_come_from_several():
    def result(probe, capability="AVX2"):
        return {"code": {"fingerprint": "f" * 64}, "environment": {} if probe is None else {"arithmetic_probe": probe, "cpu_capability": capability}}
    one_kind = {"a": result("1" * 16), "b": result("1" * 16)}
    assert machine_counts(one_kind) == {"AVX2 (probe 11111111)": 2}
    assert describe_machines(machine_counts(one_kind)) == ""
    mixed = {**one_kind, "c": result("2" * 16, "AVX512"), "d": result(None)}
    assert describe_machines(machine_counts(mixed)) == (
        "machines: 2 on AVX2 (probe 11111111), 1 on AVX512 (probe 22222222), 1 on a machine not recorded")
    summary = {"n": 4, "current": 4, "other": {}, "unrecorded": {}, "machines": dict(machine_counts(mixed))}
    assert describe(summary) == ("code: all 4 results made by the current code; "
                                 "machines: 2 on AVX2 (probe 11111111), 1 on AVX512 (probe 22222222), 1 on a machine not recorded")


def test_verify_says_when_the_rerun_ran_on_a_machine_that_rounds_otherwise(tmp_path, toy, capsys):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    folder = tmp_path / "quick" / "toy"
    for run_id, edit in (("x0", None), ("x1", "other"), ("x2", "unrecorded")):
        result = read_json(folder / f"{run_id}.json")
        if edit == "other":  # as if made on another processor, which also gave another number
            result["environment"]["arithmetic_probe"] = "0" * 16
            result["per_item"] = [5]
        elif edit == "unrecorded":  # as results made before the probe existed
            del result["environment"]["arithmetic_probe"]
        (folder / f"{run_id}.json").write_text(json.dumps(result))
    outcomes = {o.run_id: o for o in verify("toy", 3, "quick", tmp_path, runs="x[012]", progress=False)}
    assert {r: (o.identical, o.hardware) for r, o in outcomes.items()} == {
        "x0": (True, "same"), "x1": (False, "other"), "x2": (True, "unrecorded")}
    assert [o["hardware"] for o in verification_log("toy", "quick", tmp_path)[-1]["outcomes"]] == ["same", "other", "unrecorded"]
    text = describe(code_summary(load_results("toy", "quick", tmp_path), folder), latest_verification("toy", "quick", tmp_path))
    assert "2 of 3 sampled runs identical (1 rerun on a machine that rounds otherwise than the stored run's" in text
    assert main(["verify", "toy", "--runs", "x1", "--budget", "quick", "--results-dir", str(tmp_path), "--quiet"]) == 1
    assert "rerun on a machine of other arithmetic than the stored run's" in capsys.readouterr().out
