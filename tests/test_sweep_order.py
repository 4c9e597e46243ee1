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
