"""The command line: usage errors that say what is wrong, a help that answers at once."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cnaplib.__main__ import main
from cnaplib.experiments import EXPERIMENTS, RunSpec, runs_of
from toy_experiment import toy  # noqa: F401 (pytest fixture)


def usage_error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    return capsys.readouterr().err


def test_a_shard_that_selects_no_run_is_a_usage_error(tmp_path, toy, capsys):
    toy()  # three runs
    err = usage_error(["reproduce", "toy", "--budget", "quick", "--shard", "3/4", "--results-dir", str(tmp_path)], capsys)
    assert "--shard 3/4 selects no run of toy's 3 runs" in err
    err = usage_error(["reproduce", "toy", "--budget", "quick", "--runs", "x2", "--shard", "1/2", "--results-dir", str(tmp_path)], capsys)
    assert "selects no run of the 1 runs --runs selects" in err
    assert not (tmp_path / "quick").exists()  # nothing ran


def test_runs_that_match_nothing_is_a_usage_error(tmp_path, toy, capsys):
    toy()
    assert "--runs 'y*' matches no run of toy" in usage_error(["reproduce", "toy", "--budget", "quick", "--runs", "y*"], capsys)


def test_bad_jobs_device_or_ray_is_a_usage_error(tmp_path, toy, capsys, monkeypatch):
    import importlib.util

    import torch

    toy()
    base = ["reproduce", "toy", "--budget", "quick", "--results-dir", str(tmp_path)]
    for flags, message in [
        (["--jobs", "0"], "argument --jobs: must be an integer >= 1 (how many runs execute at once), got '0'"),
        (["--jobs", "two"], "argument --jobs: must be an integer >= 1 (how many runs execute at once), got 'two'"),
        (["--device", "tpu"], "argument --device: invalid choice: 'tpu'"),
        (["--ray", "headnode"], "argument --ray: must be auto, local, HOST:PORT or ray://HOST:PORT"),
    ] + ([] if torch.cuda.is_available() else [(["--device", "cuda"], "--device 'cuda' needs a CUDA GPU")]):
        assert message in usage_error(base + flags, capsys), flags
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else find_spec(name, *a))
    assert "--ray needs Ray, which is not installed" in usage_error(base + ["--ray"], capsys)
    assert not (tmp_path / "quick").exists()  # nothing ran


def test_report_on_a_missing_results_folder_is_a_usage_error(tmp_path, capsys):
    missing = tmp_path / "nowhere"
    err = usage_error(["report", "table-4.1.1", "--results-dir", str(missing)], capsys)
    assert str(missing) in err and "is not a folder" in err


def test_report_rejects_a_bad_environment_budget(monkeypatch, capsys):
    monkeypatch.setenv("CNAP_BUDGET", "bogus")
    err = usage_error(["report", "table-4.1.1"], capsys)
    assert "CNAP_BUDGET" in err and "'bogus'" in err


def test_report_of_an_experiment_shows_every_table_it_feeds(tmp_path, capsys):
    (tmp_path / "quick").mkdir()
    assert main(["report", "table-4.1", "--budget", "quick", "--results-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "table-4.1 is an experiment; it feeds table-4.1.1, table-4.1.2, table-4.1.3" in out
    for title in ("Table 4.1.1 (section 4.1)", "Table 4.1.2 (section 4.1)", "Table 4.1.3 (section 4.1)"):
        assert title in out


def test_help_imports_neither_torch_nor_pandas_and_shows_no_markup():
    code = (
        "import sys, contextlib, io\n"
        "from cnaplib.__main__ import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out, contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        "print(sorted({'torch', 'pandas'} & set(sys.modules)), '``' in out.getvalue())\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[] False"


def test_every_declared_run_id_is_shell_safe():
    for name in EXPERIMENTS:
        for budget in ("quick", "full"):
            for run in runs_of(name, budget):
                assert all(c.isalnum() or c in "._-" for c in run.run_id), run.run_id
    with pytest.raises(ValueError, match="run_id must be"):
        RunSpec("x", "MountainCarContinuous-v0 (10 bins)-seed0")
