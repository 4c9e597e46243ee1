"""Whether a MuJoCo sweep run that cannot be parked would finish in the time a session has left.

    python sweeps/fits.py RUN_ID SECONDS_LEFT    # exit 0: start it; exit 1: leave it for later

sweeps/park.sh can stop most runs and commit their checkpoints, but two kinds must finish in the
session that starts them: Stable-Baselines3's runs (sb3-*), which write no checkpoint, and the
Humanoid and HumanoidStandup CNAP runs, whose 70 MB checkpoints are too big to commit each
session. mujoco.sh --until asks this script about those. A run fits if the slowest stored run of
its setting (the run id without its seed), from the same kind of machine where there is one, took
at most SECONDS_LEFT / SAFETY; a setting with no stored run does not fit, since nothing says how
long it takes. Plain json reading, no cnaplib import: it runs once per candidate run id.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

SAFETY = 1.15  # a run beside a CI build or a notebook runs slower than the stored runs did
RESULTS = Path(__file__).resolve().parent.parent / "results" / "full"


def must_finish(run_id: str) -> bool:
    """Runs that sweeps/park.sh cannot park: no checkpoint, or one too big to commit."""
    return run_id.startswith("sb3-") or re.match(r"(manual-gaussian|reuse-policy)-Humanoid", run_id) is not None


def stored_seconds(run_id: str, probe: str | None, results: Path = RESULTS) -> list[float]:
    """Run times of the stored runs of run_id's setting, from machines with this probe if any."""
    setting = re.sub(r"-seed\d+$", "", run_id)
    times: dict[bool, list[float]] = {True: [], False: []}
    for path in results.glob(f"figure-4.4.*/{setting}-seed*.json"):
        result = json.loads(path.read_text())
        seconds = [result[k] for k in ("wall_seconds", "train_seconds") if isinstance(result.get(k), (int, float))]
        if seconds:
            same = result.get("environment", {}).get("arithmetic_probe") == probe
            times[same].append(max(seconds))
    return times[True] or times[False]


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3):
        print("usage: python sweeps/fits.py RUN_ID SECONDS_LEFT [PROBE]", file=sys.stderr)
        return 2
    run_id, left = argv[0], argv[1]
    try:
        left_s = float(left)
    except ValueError:
        print(f"sweeps/fits.py: SECONDS_LEFT must be a number of seconds, got {left!r}", file=sys.stderr)
        return 2
    if not must_finish(run_id):
        return 0
    times = stored_seconds(run_id, argv[2] if len(argv) == 3 else None, RESULTS)
    return 0 if times and max(times) * SAFETY <= left_s else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
