"""Commit the MuJoCo sweep's finished runs: one commit per result, with its figure redrawn.

    .venv/bin/python sweeps/land.py            # land every finished run git does not track yet
    .venv/bin/python sweeps/land.py --dry-run  # print what it would land, and change nothing

A run the sweep finishes writes results/full/<experiment>/<run_id>.json and deletes its checkpoint;
a checkpoint parked in an earlier session is still tracked, and the probe file beside it
(<run_id>.ckpt.machine) is left behind. For each such result this script checks that the code
that made it is the code checked out here (its fingerprint, and `dirty: false`), stages the json,
drops the finished run's checkpoint files from git and from the disk, redraws the experiment's
figure (`report EXPERIMENT --budget full`) and commits those files alone, with the numbers a
reader of the log wants in the message. Everything else in the work tree is left as it is. The
chapter prose that checks seed counts (learning_curves.written_for) is not touched: rewriting
that is the author's job, and executing chapter 6 says which cells it concerns.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
EXPERIMENTS = ("figure-4.4.2", "figure-4.4.3", "figure-4.4.4")


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True).stdout


def finished_untracked(repo: Path = REPO) -> list[Path]:
    """Result files of the MuJoCo experiments that git does not track yet (not the _*-logs)."""
    listed = git(repo, "ls-files", "--others", "--exclude-standard", "--", *(f"results/full/{e}" for e in EXPERIMENTS))
    return sorted(repo / p for p in listed.split() if p.endswith(".json") and not Path(p).name.startswith("_"))


def redraw(repo: Path, experiment: str) -> None:
    """The experiment's figure, drawn again from every result now in the store."""
    subprocess.run([sys.executable, "-m", "cnaplib", "report", experiment, "--budget", "full"], cwd=repo, check=True,
                   env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}, stdout=subprocess.DEVNULL)


def summary(result: dict) -> str:
    """What the commit message says of a run: its numbers, its machine and its code."""
    from cnaplib.paper import DISPLAY_NAMES

    params, env = result["spec"]["params"], result["environment"]
    minutes = result["train_seconds"] / 60
    return (f"{DISPLAY_NAMES.get(params['row'], params['row'])} {params['env'].removesuffix('-v5')} seed {params['seed']} "
            f"(final {result['final']:.1f}, best during training {result['best-during-training']:.1f}, "
            f"curve end {result['curve']['mean_return'][-1]:.1f}, {minutes:.0f} min of training), "
            f"{env.get('cpu_capability', 'machine not recorded')} (probe {env.get('arithmetic_probe', '?')[:8]}), "
            f"fingerprint {result['code']['fingerprint'][:7]}")


def land(path: Path, fingerprint: str, dry_run: bool = False, repo: Path = REPO, draw=redraw) -> str:
    """Commit one finished run (see the module's docstring); return the commit message."""
    result = json.loads(path.read_text())
    code = result.get("code", {})
    if code.get("fingerprint") != fingerprint or code.get("dirty", True):
        raise SystemExit(f"sweeps/land.py: {path.relative_to(repo)} was made by code {code.get('fingerprint', '?')[:7]} "
                         f"(dirty: {code.get('dirty')}), not by the checked-out code {fingerprint[:7]}: land it by "
                         "hand, or check out the commit that made it")
    experiment, run_id = path.parent.name, path.stem
    message = f"Result: {summary(result)}; {experiment} redrawn"
    print(("would commit: " if dry_run else "") + message)
    if dry_run:
        return message
    leftovers = [path.with_name(run_id + suffix) for suffix in (".ckpt", ".ckpt.machine")]
    tracked = git(repo, "ls-files", "--", *(str(p.relative_to(repo)) for p in leftovers)).split()
    if tracked:
        git(repo, "rm", "-q", "--cached", "--", *tracked)
    for p in leftovers:
        p.unlink(missing_ok=True)
    draw(repo, experiment)
    files = [str(path.relative_to(repo)), str(path.with_name(f"{experiment}.png").relative_to(repo))]
    git(repo, "add", "--", *files)
    git(repo, "commit", "-q", "-m", message, "--", *files, *tracked)
    return message


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dry-run", action="store_true", help="print what would be landed, change nothing")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(REPO))
    from cnaplib.experiments.provenance import source_fingerprint

    fingerprint = source_fingerprint()
    paths = finished_untracked()
    if not paths:
        print("sweeps/land.py: no finished run to land")
    for path in paths:
        land(path, fingerprint, args.dry_run)


if __name__ == "__main__":
    main()
