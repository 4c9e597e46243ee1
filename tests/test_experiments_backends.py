"""Backends of reproduce: local workers and Ray write the serial path's files; claims, reruns, errors, devices.

A toy experiment registered here is not visible in a worker process, so the tests that cross
processes run two of the cheapest real quick runs: table-4.1's caveman and caterpillar cells at
20x5 (about 0.1 s each, plus the imports of a fresh worker). The local Ray cluster starts once for
the module (tens of seconds on two busy cores).
"""

from __future__ import annotations

import json
import os

import pytest

from cnaplib.__main__ import main
from cnaplib.devices import DEVICE_ENV, DeviceError, current_device, resolve_device
from cnaplib.experiments import EXPERIMENTS, Experiment, RunSpec, get_experiment, reproduce, runner, runs_of
from cnaplib.experiments.backends import start_local_ray
from cnaplib.experiments.store import try_claim
from cnaplib.experiments.verify import comparable
from cnaplib.io import read_json
from toy_experiment import files, toy  # noqa: F401 (pytest fixture)

NAME = "table-4.1"
RUNS = ["caveman-20x5", "caterpillar-20x5"]
GLOB = "ca*-20x5"  # the same two runs, as --runs selects them


def results(root) -> dict[str, str]:
    """File name -> the result without timings and provenance, as canonical JSON (NaN == NaN)."""
    folder = root / "quick" / NAME
    return {name: json.dumps(comparable(read_json(folder / name)), sort_keys=True) for name in files(folder) if name.endswith(".json")}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The two runs executed the original way, in this process: what every backend must match."""
    root = tmp_path_factory.mktemp("serial")
    summary = reproduce(NAME, "quick", root, progress=False, run_ids=RUNS)
    assert summary.executed == RUNS and summary.backend == "serial"
    out = results(root)
    assert sorted(out) == sorted(f"{r}.json" for r in RUNS)
    return out


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray cluster of 2 CPUs for the module; reproduce(ray=...) runs on this connection."""
    pytest.importorskip("ray")
    ray = start_local_ray(2)
    yield ray
    ray.shutdown()


# --------------------------------------------------------------------------------------------
# Devices
# --------------------------------------------------------------------------------------------


def test_devices_here(monkeypatch):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    assert resolve_device("auto") == "cpu" and resolve_device("cpu") == "cpu"
    with pytest.raises(DeviceError, match="--device 'cuda' needs a CUDA GPU"):
        resolve_device("cuda")
    with pytest.raises(DeviceError, match=r"--device must be one of \['cpu', 'cuda', 'auto'\], got 'tpu'"):
        resolve_device("tpu")
    assert resolve_device("auto", gpus=2) == "cuda"  # a Ray cluster's GPUs decide for its runs
    monkeypatch.delenv(DEVICE_ENV, raising=False)
    assert current_device() == "cpu"
    monkeypatch.setenv(DEVICE_ENV, "auto")
    assert current_device() == "cpu"
    monkeypatch.setenv(DEVICE_ENV, "gpu")
    with pytest.raises(DeviceError, match="environment variable CNAP_DEVICE must be one of .*'gpu'"):
        current_device()


def test_a_result_records_its_device_and_the_variable_is_restored(tmp_path, toy, monkeypatch):
    toy()
    monkeypatch.delenv(DEVICE_ENV, raising=False)
    reproduce("toy", "quick", tmp_path, progress=False, device="auto", run_ids=["x0"])
    assert read_json(tmp_path / "quick" / "toy" / "x0.json")["environment"]["device"] == "cpu"
    assert DEVICE_ENV not in os.environ


def test_bad_jobs_ray_or_device_is_refused_before_any_run(tmp_path, toy):
    t = toy()
    for kwargs, match in [
        ({"jobs": 0}, r"jobs \(--jobs\) must be an integer >= 1.*got 0"),
        ({"jobs": True}, r"jobs \(--jobs\) must be an integer >= 1.*got True"),
        ({"jobs": 2.0}, r"jobs \(--jobs\) must be an integer >= 1.*got 2.0"),
        ({"ray": "headnode"}, r"ray \(--ray\) must be 'auto', 'local', HOST:PORT or ray://HOST:PORT, got 'headnode'"),
        ({"device": "tpu"}, r"device must be one of \['cpu', 'cuda', 'auto'\], got 'tpu'"),
    ]:
        with pytest.raises(ValueError, match=match):
            reproduce("toy", "quick", tmp_path, progress=False, **kwargs)
    assert t.calls == [] and not (tmp_path / "quick").exists()


# --------------------------------------------------------------------------------------------
# Local worker processes
# --------------------------------------------------------------------------------------------


def test_jobs_2_writes_the_serial_files_and_a_rerun_skips_them(tmp_path, serial, capsys):
    argv = ["reproduce", NAME, "--budget", "quick", "--runs", GLOB, "--jobs", "2", "--quiet", "--results-dir", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "executed 2 runs, skipped 0" in out and "(2 local worker processes)" in out
    assert results(tmp_path) == serial
    env = read_json(tmp_path / "quick" / NAME / f"{RUNS[0]}.json")["environment"]
    assert env["device"] == "cpu" and env["torch"]
    summary = reproduce(NAME, "quick", tmp_path, progress=False, run_ids=RUNS, jobs=2)
    assert summary.executed == [] and summary.skipped == RUNS


def test_jobs_2_leaves_a_run_claimed_by_another_process_to_it(tmp_path):
    claim = try_claim(tmp_path / "quick" / NAME / f"{RUNS[0]}.json")  # as another process would
    try:
        summary = reproduce(NAME, "quick", tmp_path, progress=False, run_ids=RUNS, jobs=2)
    finally:
        claim.release()
    assert summary.executed == [RUNS[1]] and summary.claimed_elsewhere == {RUNS[0]: os.getpid()}
    assert files(tmp_path / "quick" / NAME) == [f"{RUNS[1]}.json"]


def test_a_failing_run_in_a_worker_releases_every_claim_and_raises(tmp_path, monkeypatch):
    good = next(r for r in runs_of(NAME, "quick") if r.run_id == RUNS[0])
    bad = RunSpec(NAME, "nope-20x5", {**good.params, "family": "nope"})  # the worker's table-4.1 refuses it
    real = get_experiment(NAME)
    monkeypatch.setitem(EXPERIMENTS, NAME, Experiment(NAME, real.tables, lambda budget: [good, bad], real.execute,
                                                      result_keys=real.result_keys))
    with pytest.raises(ValueError, match="graph_type must be one of"):
        reproduce(NAME, "quick", tmp_path, progress=False, jobs=2)
    left = files(tmp_path / "quick" / NAME)
    assert not any(name.endswith(".lock") for name in left) and "nope-20x5.json" not in left


def test_an_interruption_under_jobs_2_releases_every_claim_and_reraises(tmp_path, monkeypatch):
    def interrupted(path, record):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "write_result", interrupted)  # Ctrl-C as the first result comes back
    with pytest.raises(KeyboardInterrupt):
        reproduce(NAME, "quick", tmp_path, progress=False, run_ids=RUNS, jobs=2)
    assert files(tmp_path / "quick" / NAME) == []  # no result, no lock left behind


# --------------------------------------------------------------------------------------------
# Ray
# --------------------------------------------------------------------------------------------


def test_ray_writes_the_serial_files_and_a_rerun_skips_them(tmp_path, serial, local_ray, capsys):
    # --ray with no address: a local cluster; this process is connected to one already, so it runs there
    assert main(["reproduce", NAME, "--budget", "quick", "--runs", GLOB, "--quiet", "--results-dir", str(tmp_path), "--ray"]) == 0
    out = capsys.readouterr().out
    assert "executed 2 runs, skipped 0" in out and "(the Ray cluster this process is connected to, 2 runs at a time)" in out
    assert results(tmp_path) == serial
    assert read_json(tmp_path / "quick" / NAME / f"{RUNS[0]}.json")["environment"]["device"] == "cpu"
    for kwargs in ({"ray": "local"}, {"jobs": 2}, {}):
        summary = reproduce(NAME, "quick", tmp_path, progress=False, run_ids=RUNS, **kwargs)
        assert summary.executed == [] and summary.skipped == RUNS


def test_ray_refuses_a_result_made_by_other_code(tmp_path, local_ray, monkeypatch):
    other = {"fingerprint": "0" * 64, "commit": None, "dirty": None}
    monkeypatch.setattr(runner, "code_identity", lambda: other)
    with pytest.raises(RuntimeError, match="executed by other code than this process's"):
        reproduce(NAME, "quick", tmp_path, progress=False, run_ids=RUNS[:1], ray="local")
    assert files(tmp_path / "quick" / NAME) == []


def test_ray_refuses_cuda_on_a_cluster_without_gpus(tmp_path, local_ray):
    with pytest.raises(DeviceError, match="--device 'cuda' needs a CUDA GPU"):
        reproduce(NAME, "quick", tmp_path, progress=False, run_ids=RUNS, ray="local", device="cuda")
    assert files(tmp_path / "quick" / NAME) == []
