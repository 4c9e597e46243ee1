"""sweeps/park.sh stops the MuJoCo sweep before a session ends without losing its runs' work: it stops
each run being executed right after that run's next checkpoint, and its worker; stops a run that
writes none at once; leaves claims of dead processes alone; and removes the record of the machine a
run began on where that run left no checkpoint. Runs here are stand-in processes that hold a claim
and write a checkpoint when told."""

import os
import subprocess
import sys
import time
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "sweeps" / "park.sh"

# a stand-in run: claims nothing itself, writes its checkpoint when the file "go" appears, then idles
RUN = """
import os, sys, time
from pathlib import Path
ckpt, go = Path(sys.argv[1]), Path(sys.argv[2])
while not go.exists():
    time.sleep(0.05)
tmp = ckpt.with_name("." + ckpt.name + ".tmp")
tmp.write_bytes(b"new")
os.replace(tmp, ckpt)
time.sleep(600)
"""


def start_run(folder: Path, run_id: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", RUN, str(folder / f"{run_id}.ckpt"), str(folder / f"{run_id}.go")])
    (folder / f"{run_id}.lock").write_text(str(proc.pid))
    return proc


def test_park_stops_each_run_after_its_next_checkpoint_and_sb3_runs_at_once(tmp_path):
    folder = tmp_path / "figure-4.4.3"
    folder.mkdir()
    (folder / "ppo-HalfCheetah-v5-seed0.ckpt").write_bytes(b"old")
    for run_id in ("ppo-HalfCheetah-v5-seed0", "sb3-ppo-HalfCheetah-v5-seed0"):  # the worker's records of each run's machine
        (folder / f"{run_id}.ckpt.machine").write_text("acb880ba8f8e9946\n")
    cnap = start_run(folder, "ppo-HalfCheetah-v5-seed0")
    sb3 = start_run(folder, "sb3-ppo-HalfCheetah-v5-seed0")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (folder / "manual-gaussian-HalfCheetah-v5-seed1.lock").write_text(str(dead.pid))
    try:
        park = subprocess.Popen(["bash", str(SCRIPT), "--results", str(tmp_path)], stdout=subprocess.PIPE, text=True)
        time.sleep(3)
        assert sb3.poll() is not None  # no checkpoint to wait for
        assert cnap.poll() is None  # still waiting: its checkpoint has not changed yet
        (folder / "ppo-HalfCheetah-v5-seed0.go").touch()
        out, _ = park.communicate(timeout=60)
        assert park.returncode == 0
        assert cnap.wait(timeout=10) is not None
        assert (folder / "ppo-HalfCheetah-v5-seed0.ckpt").read_bytes() == b"new"  # stopped after writing it
        assert f"parked {folder / 'ppo-HalfCheetah-v5-seed0.ckpt'}" in out
        assert "stopped sb3-ppo-HalfCheetah-v5-seed0 (it writes no checkpoint" in out
        assert "manual-gaussian" not in out  # a dead process's claim is nobody's to stop
        assert out.endswith("commit the checkpoints and the machine each was written on: "
                            f"git add {tmp_path}/*/*.ckpt {tmp_path}/*/*.ckpt.machine\n")
        assert (folder / "ppo-HalfCheetah-v5-seed0.ckpt.machine").exists()  # kept beside its checkpoint
        assert not (folder / "sb3-ppo-HalfCheetah-v5-seed0.ckpt.machine").exists()  # no checkpoint: nothing to describe
    finally:
        for proc in (cnap, sb3):
            proc.kill()


def test_park_stops_the_worker_too_and_a_run_with_no_new_checkpoint_after_the_timeout(tmp_path):
    folder = tmp_path / "figure-4.4.2"
    folder.mkdir()
    ckpt, go, lock = (folder / f"ppo-Swimmer-v5-seed0.{suffix}" for suffix in ("ckpt", "go", "lock"))
    # a stand-in worker named like the sweep's: it runs one run, and would then take the next
    worker_script = tmp_path / "mujoco.sh"
    worker_script.write_text(f'"{sys.executable}" -c "$1" {ckpt} {go} & echo $! > {lock}; wait; sleep 600\n')
    worker = subprocess.Popen(["bash", str(worker_script), RUN])
    try:
        for _ in range(100):
            if lock.exists() and lock.read_text().strip():
                break
            time.sleep(0.05)
        run_pid = int(lock.read_text())
        out = subprocess.run(["bash", str(SCRIPT), "--results", str(tmp_path), "--timeout", "1"],
                             capture_output=True, text=True, timeout=60).stdout
        assert worker.wait(timeout=10) is not None
        assert subprocess.run(["ps", "-o", "stat=", "-p", str(run_pid)], capture_output=True, text=True).stdout.strip()[:1] in ("", "Z")
        assert "stopped ppo-Swimmer-v5-seed0 with no checkpoint" in out
    finally:
        worker.kill()


def test_bad_arguments_are_refused_naming_them(tmp_path):
    for args, message in [(["--timeout", "soon"], "--timeout must be a whole number of seconds, got 'soon'"),
                          (["--results", str(tmp_path / "nowhere")], "is not a folder"),
                          (["--now"], "unknown argument '--now'")]:
        out = subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True)
        assert out.returncode == 2, args
        assert message in out.stderr
    assert os.access(SCRIPT, os.X_OK)


def test_park_says_so_when_nothing_is_running(tmp_path):
    out = subprocess.run(["bash", str(SCRIPT), "--results", str(tmp_path)], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0
    assert out.stdout == f"no run with a checkpoint is being executed under {tmp_path}\n"
