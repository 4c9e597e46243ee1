"""sweeps/land.py commits each finished sweep run on its own: the result, its redrawn figure, and
the removal of the checkpoint it was resumed from, with the run's numbers in the message; it leaves
every other change in the work tree alone and refuses a result made by other code. Run here on a
throwaway git repository, with a stand-in for the figure."""

import importlib.util
import json
import subprocess
from pathlib import Path

import pytest

spec = importlib.util.spec_from_file_location("land", Path(__file__).resolve().parents[1] / "sweeps" / "land.py")
land = importlib.util.module_from_spec(spec)
spec.loader.exec_module(land)

FINGERPRINT = "f" * 64


def git(repo, *args):
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True).stdout


def result(fingerprint=FINGERPRINT, dirty=False):
    return {"spec": {"params": {"row": "manual-gaussian", "env": "Swimmer-v5", "seed": 3}},
            "final": 103.17, "best-during-training": 109.26, "curve": {"mean_return": [1.0, 107.16]},
            "train_seconds": 3648.5, "environment": {"cpu_capability": "AVX2", "arithmetic_probe": "acb880ba8f8e9946"},
            "code": {"fingerprint": fingerprint, "dirty": dirty}}


@pytest.fixture
def repo(tmp_path):
    folder = tmp_path / "results" / "full" / "figure-4.4.2"
    folder.mkdir(parents=True)
    git(tmp_path, "init", "-q")
    git(tmp_path, "config", "user.email", "t@t")
    git(tmp_path, "config", "user.name", "t")
    for name, text in (("manual-gaussian-Swimmer-v5-seed3.ckpt", "parked"), ("manual-gaussian-Swimmer-v5-seed3.ckpt.machine", "acb880ba"),
                       ("figure-4.4.2.png", "old figure"), ("ppo-Swimmer-v5-seed0.json", "{}")):
        (folder / name).write_text(text)
    (tmp_path / "notes.md").write_text("draft")
    git(tmp_path, "add", ".")
    git(tmp_path, "commit", "-q", "-m", "start")
    return tmp_path


def draw(repo, experiment):
    (repo / "results" / "full" / experiment / f"{experiment}.png").write_text("new figure")


def test_land_commits_the_result_its_figure_and_the_removal_of_its_checkpoint_only(repo):
    folder = repo / "results" / "full" / "figure-4.4.2"
    (folder / "manual-gaussian-Swimmer-v5-seed3.json").write_text(json.dumps(result()))
    (folder / "uniform-Swimmer-v5-seed3.ckpt.machine").write_text("acb880ba")  # a run still going: not landed
    (repo / "notes.md").write_text("edited, not to be committed")
    paths = land.finished_untracked(repo)
    assert paths == [folder / "manual-gaussian-Swimmer-v5-seed3.json"]
    message = land.land(paths[0], FINGERPRINT, repo=repo, draw=draw)
    assert message == ("Result: CNAP-R Manual-Gaussian Swimmer seed 3 (final 103.2, best during training 109.3, curve end 107.2, "
                       "61 min of training), AVX2 (probe acb880ba), fingerprint fffffff; figure-4.4.2 redrawn")
    assert git(repo, "log", "-1", "--format=%s") == message + "\n"
    changed = git(repo, "show", "--name-status", "--format=", "HEAD").split("\n")
    assert sorted(filter(None, changed)) == sorted(f"{status}\tresults/full/figure-4.4.2/{name}" for status, name in (
        ("A", "manual-gaussian-Swimmer-v5-seed3.json"), ("M", "figure-4.4.2.png"),
        ("D", "manual-gaussian-Swimmer-v5-seed3.ckpt"), ("D", "manual-gaussian-Swimmer-v5-seed3.ckpt.machine")))
    assert not (folder / "manual-gaussian-Swimmer-v5-seed3.ckpt").exists()
    assert (folder / "uniform-Swimmer-v5-seed3.ckpt.machine").exists()
    assert git(repo, "status", "--short").split("\n")[:2] == [" M notes.md", "?? results/full/figure-4.4.2/uniform-Swimmer-v5-seed3.ckpt.machine"]
    assert land.finished_untracked(repo) == []


@pytest.mark.parametrize("fingerprint, dirty", [("e" * 64, False), (FINGERPRINT, True)])
def test_land_refuses_a_result_the_checked_out_code_did_not_make(repo, fingerprint, dirty):
    path = repo / "results" / "full" / "figure-4.4.2" / "manual-gaussian-Swimmer-v5-seed3.json"
    path.write_text(json.dumps(result(fingerprint, dirty)))
    with pytest.raises(SystemExit, match="manual-gaussian-Swimmer-v5-seed3.json was made by code"):
        land.land(path, FINGERPRINT, repo=repo, draw=draw)
    assert git(repo, "log", "--format=%s") == "start\n"


def test_dry_run_changes_nothing(repo):
    path = repo / "results" / "full" / "figure-4.4.2" / "manual-gaussian-Swimmer-v5-seed3.json"
    path.write_text(json.dumps(result()))
    assert land.land(path, FINGERPRINT, dry_run=True, repo=repo, draw=draw).startswith("Result: CNAP-R Manual-Gaussian")
    assert git(repo, "log", "--format=%s") == "start\n" and (path.with_name(path.stem + ".ckpt")).exists()
