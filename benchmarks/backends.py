"""Wall time of whole reproductions under each backend: --jobs 1, --jobs 2 and a local Ray of 2 CPUs.

    python benchmarks/backends.py [--experiments table-4.1 table-4.2.1] [--budget full] [--jobs 2] [--keep results]

Each experiment is reproduced from scratch, into a fresh temporary results folder, under each
backend in turn, in one sitting (so the three see the same machine and the same load). The three
folders must hold the same results, timings and provenance aside (what ``verify`` ignores); the
script says which files differ, if any, and then exits with status 1. The wall times go to
``results/benchmarks/backends.json``, which the book's page on running on a cluster points to.
The Ray wall time includes starting the local cluster and shutting it down
(``startup_seconds`` says how much of it went to the start).

At the full budget this takes about an hour on two cores; ``--budget quick`` checks the script.
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from record import write_benchmark  # benchmarks/record.py

from cnaplib.experiments import RESULTS_DIR, reproduce
from cnaplib.experiments.verify import comparable
from cnaplib.io import read_json


def backends(jobs: int) -> dict[str, dict]:
    """label -> the keywords of reproduce that select the backend."""
    return {"jobs 1": {"jobs": 1}, f"jobs {jobs}": {"jobs": jobs}, f"ray local ({jobs} CPUs)": {"ray": "local", "jobs": jobs}}


def contents(folder: Path) -> dict[str, str]:
    """File name -> its result without timings and provenance, as canonical JSON."""
    return {p.name: json.dumps(comparable(read_json(p)), sort_keys=True) for p in sorted(folder.glob("*.json"))}


def measure(name: str, budget: str, jobs: int, progress: bool, keep: Path | None = None) -> dict:
    """Reproduce ``name`` under each backend; wall times and whether the results agree.

    ``keep``: the ``--jobs N`` reproduction writes into this results folder instead of a temporary
    one (its folder for ``name`` must hold no results yet), so the measurement is also the rerun.
    """
    timings, folders = {}, {}
    for label, kwargs in backends(jobs).items():
        with tempfile.TemporaryDirectory(prefix="cnaplib-backends-") as tmp:
            into = keep if keep is not None and label == f"jobs {jobs}" else tmp
            start = time.perf_counter()
            summary = reproduce(name, budget, into, progress=progress, **kwargs)
            wall = time.perf_counter() - start
            folders[label] = contents(summary.directory)
        timings[label] = {"wall_seconds": round(wall, 1), "startup_seconds": round(summary.startup_seconds, 1),
                          "runs": len(summary.executed), "backend": summary.backend}
        print(f"{name} ({budget}), {label}: {len(summary.executed)} runs in {wall:.1f}s ({summary.backend})")
    reference_label = next(iter(folders))
    reference = folders[reference_label]
    differing = {label: sorted(set(reference) ^ set(files) | {f for f in reference if files.get(f) != reference[f]})
                 for label, files in folders.items() if label != reference_label}
    serial = timings[reference_label]["wall_seconds"]
    return {
        "runs": timings[reference_label]["runs"],
        "backends": timings,
        "speed_up_over_jobs_1": {label: round(serial / t["wall_seconds"], 2) for label, t in timings.items() if t["wall_seconds"] > 0},
        "identical_results": not any(differing.values()),
        "files_that_differ": {label: files for label, files in differing.items() if files},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--experiments", nargs="+", default=["table-4.1", "table-4.2.1"], metavar="NAME",
                        help="which experiments (default: %(default)s)")
    parser.add_argument("--budget", choices=("quick", "full"), default="full", help="default: %(default)s")
    parser.add_argument("--jobs", type=int, default=2, help="workers of --jobs N and CPUs of the local Ray (default: %(default)s)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--out", default=str(RESULTS_DIR / "benchmarks" / "backends.json"),
                        help="where the wall times are written (default: %(default)s)")
    parser.add_argument("--keep", metavar="RESULTS_DIR", type=Path, default=None,
                        help="write the --jobs N reproduction into this results folder (e.g. results), "
                             "whose folders for the experiments must hold no results yet")
    args = parser.parse_args()
    if args.jobs < 2:
        parser.error(f"--jobs must be at least 2 (it is compared with --jobs 1), got {args.jobs}")
    if args.keep is not None:
        full = [name for name in args.experiments if any((args.keep / args.budget / name).glob("*.json"))]
        if full:
            parser.error(f"--keep {args.keep}: {', '.join(str(args.keep / args.budget / n) for n in full)} "
                         "already hold results; move them away first")
    measured = {name: measure(name, args.budget, args.jobs, not args.quiet, args.keep) for name in args.experiments}
    command = "python benchmarks/backends.py " + " ".join(sys.argv[1:])
    write_benchmark(args.out, command.strip(), {"budget": args.budget, "jobs": args.jobs, "cpus": os.cpu_count()},
                    experiments=measured)
    differ = {name: m["files_that_differ"] for name, m in measured.items() if not m["identical_results"]}
    if differ:
        print(f"results differ between backends (timings and provenance aside): {differ}")
        return 1
    print("every backend wrote the same results (timings and provenance aside)")
    return 0


if __name__ == "__main__":  # the guard matters: worker processes import this file again
    sys.exit(main())
