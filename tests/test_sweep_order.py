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
