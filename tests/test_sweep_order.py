"""sweeps/mujoco-order.txt, the order the MuJoCo sweep's workers take runs in, must name every
declared full-budget run of figures 4.4.2-4.4.4 exactly once, and nothing else: a run missing
from it would never be run by the sweep, an unknown id would be tried and refused."""

import subprocess
from collections import Counter
from pathlib import Path

from cnaplib.experiments import mujoco, runs_of

ORDER = Path(__file__).resolve().parents[1] / "sweeps" / "mujoco-order.txt"


def test_the_sweep_order_names_every_declared_mujoco_run_once():
    listed = [line.strip() for line in ORDER.read_text().splitlines() if line.strip()]
    declared = {r.run_id for name in mujoco.FIGURES for r in runs_of(name, "full")}
    assert [i for i, n in Counter(listed).items() if n > 1] == []
    assert sorted(set(listed) - declared) == []
    assert sorted(declared - set(listed)) == []


def test_the_worker_finds_the_experiment_of_each_run_as_the_registry_does():
    declared = {r.run_id: name for name in mujoco.FIGURES for r in runs_of(name, "full")}
    ids = sorted(declared)
    script = ORDER.parent / "mujoco.sh"
    # the worker's own function, run on every id in one shell
    out = subprocess.run(["bash", "-c", f'source <(sed -n "/^experiment_of()/,/^}}/p" {script}); '
                          'for id in "$@"; do experiment_of "$id"; done', "bash", *ids],
                         capture_output=True, text=True, check=True).stdout.split()
    assert dict(zip(ids, out)) == declared


def _next_run(tmp_path, order_ids, probe, env=None):
    """mujoco.sh's next_run and same_machine, run on a results folder of our making."""
    import os

    script = ORDER.parent / "mujoco.sh"
    order = tmp_path / "order.txt"
    order.write_text("\n".join(order_ids) + "\n")
    functions = 'source <(sed -n "/^experiment_of()/,/^}/p; /^same_machine()/,/^}/p; /^next_run()/,/^}/p" "$1")'
    return subprocess.run(["bash", "-c", f'{functions}; order="$2" results="$3" probe="$4"; next_run', "bash",
                           str(script), str(order), str(tmp_path), probe],
                          capture_output=True, text=True, check=True, env={**os.environ, **(env or {})}).stdout.strip()


def test_the_worker_resumes_a_checkpoint_only_on_the_kind_of_machine_that_wrote_it(tmp_path):
    folder = tmp_path / "full" / "figure-4.4.2"
    folder.mkdir(parents=True)
    ids = ["ppo-Swimmer-v5-seed0", "ppo-Swimmer-v5-seed1"]
    (folder / f"{ids[0]}.ckpt").write_bytes(b"state")
    (folder / f"{ids[0]}.ckpt.machine").write_text("aaaa\n")
    assert _next_run(tmp_path, ids, "aaaa") == ids[0]  # written here: resume it
    assert _next_run(tmp_path, ids, "bbbb") == ids[1]  # written on another kind: leave it for that kind
    assert (folder / f"{ids[0]}.ckpt").exists()
    assert _next_run(tmp_path, ids, "bbbb", {"SWEEP_RESTART_OTHER_MACHINE": "1"}) == ids[0]  # or start it afresh here
    assert not (folder / f"{ids[0]}.ckpt").exists() and (folder / f"{ids[0]}.ckpt.other-machine").read_bytes() == b"state"


def test_a_dry_run_sets_no_checkpoint_aside(tmp_path):
    folder = tmp_path / "full" / "figure-4.4.2"
    folder.mkdir(parents=True)
    ids = ["ppo-Swimmer-v5-seed0"]
    (folder / f"{ids[0]}.ckpt").write_bytes(b"state")
    (folder / f"{ids[0]}.ckpt.machine").write_text("aaaa\n")
    assert _next_run(tmp_path, ids, "bbbb", {"SWEEP_RESTART_OTHER_MACHINE": "1", "dry": "1"}) == ids[0]
    assert (folder / f"{ids[0]}.ckpt").read_bytes() == b"state"


def _fits():
    import importlib.util

    spec = importlib.util.spec_from_file_location("fits", ORDER.parent / "fits.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_only_runs_that_cannot_be_parked_must_finish_in_their_session():
    fits = _fits()
    declared = [r.run_id for name in mujoco.FIGURES for r in runs_of(name, "full")]
    must = {i for i in declared if fits.must_finish(i)}
    assert "sb3-ppo-Swimmer-v5-seed0" in must and "reuse-policy-HumanoidStandup-v5-seed3" in must
    assert "manual-gaussian-Humanoid-v5-seed0" in must
    assert must.isdisjoint({"ppo-Humanoid-v5-seed0", "manual-gaussian-HalfCheetah-v5-seed0", "expand-all-Swimmer-v5-seed1"})


def test_a_run_fits_by_the_slowest_stored_run_of_its_setting_on_the_same_kind_of_machine(tmp_path):
    import json

    fits = _fits()
    folder = tmp_path / "figure-4.4.4"
    folder.mkdir()
    for seed, seconds, probe in ((0, 3000.0, "aaaa"), (1, 2000.0, "bbbb"), (2, 2500.0, "bbbb")):
        (folder / f"sb3-ppo-Humanoid-v5-seed{seed}.json").write_text(json.dumps(
            {"wall_seconds": seconds, "train_seconds": seconds - 10, "environment": {"arithmetic_probe": probe}}))
    assert sorted(fits.stored_seconds("sb3-ppo-Humanoid-v5-seed3", "bbbb", tmp_path)) == [2000.0, 2500.0]
    assert sorted(fits.stored_seconds("sb3-ppo-Humanoid-v5-seed3", "cccc", tmp_path)) == [2000.0, 2500.0, 3000.0]  # none from this kind: all
    assert fits.stored_seconds("sb3-ppo-HumanoidStandup-v5-seed3", "bbbb", tmp_path) == []
    fits.RESULTS = tmp_path
    assert fits.main(["sb3-ppo-Humanoid-v5-seed3", str(2500 * fits.SAFETY + 1), "bbbb"]) == 0
    assert fits.main(["sb3-ppo-Humanoid-v5-seed3", str(2500 * fits.SAFETY - 1), "bbbb"]) == 1
    assert fits.main(["sb3-ppo-HumanoidStandup-v5-seed3", "1e9", "bbbb"]) == 1  # never timed: nothing says it fits
    assert fits.main(["ppo-Humanoid-v5-seed3", "0", "bbbb"]) == 0  # can be parked: start it whatever the time
    assert fits.main(["ppo-Humanoid-v5-seed3", "soon"]) == 2


def test_with_a_deadline_the_worker_passes_over_a_run_it_could_neither_finish_nor_park(tmp_path):
    import sys
    import time

    ids = ["sb3-ppo-Humanoid-v5-seed4", "ppo-Humanoid-v5-seed4"]
    (tmp_path / "full" / "figure-4.4.4").mkdir(parents=True)
    soon = {"until": "soon", "deadline": str(int(time.time()) + 100), "python": sys.executable, "repo": str(ORDER.parents[1])}
    assert _next_run(tmp_path, ids, "aaaa") == ids[0]
    assert _next_run(tmp_path, ids, "aaaa", soon) == ids[1]  # SB3 writes no checkpoint, and no run takes 100 s
