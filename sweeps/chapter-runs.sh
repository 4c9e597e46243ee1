#!/usr/bin/env bash
# The runs the chapters train, made ahead of the notebooks by N processes side by side (`make book`
# and `make test` call this first). Each process goes down the same list of experiments and
# claims only runs no other process is executing, so the cores stay busy to the end; the
# notebooks then find their runs stored and only read and draw. Results are the same files,
# bit for bit, as a notebook would write itself.
#
#     sweeps/chapter-runs.sh [N]   # N processes (default 2), at the budget $CNAP_BUDGET (default quick)
#
# The list is longest first. An experiment missing from it is still made, by its notebook, at
# one run at a time (tests/test_chapter_runs.py checks that it names every experiment a notebook
# reproduces by name).
set -uo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
n="${1:-2}"
[[ "$n" =~ ^[1-9][0-9]*$ ]] || { echo "sweeps/chapter-runs.sh: N must be a whole number >= 1, got '$n'" >&2; exit 2; }
python="$repo/.venv/bin/python"
[ -x "$python" ] || { echo "sweeps/chapter-runs.sh: $python is missing: run 'make venv' first" >&2; exit 2; }
budget="${CNAP_BUDGET:-quick}"
EXPERIMENTS=(table-4.2.1 executor-ablation ppo-reference as-coded-ablation table-4.2.1-as-coded table-4.3
             table-4.3.1-as-coded figure-4.4.2 figure-4.4.4 figure-4.4.3 figure-4.2.2 table-4.1)
export MUJOCO_GL="${MUJOCO_GL:-egl}" CNAP_THREADS=1 OMP_NUM_THREADS=1

worker() {
  local name
  for name in "${EXPERIMENTS[@]}"; do
    "$python" -m cnaplib reproduce "$name" --budget "$budget" --quiet | sed "s/^/[process $1] /" || return 1
  done
}

echo "the chapters' runs ($budget budget), made by $n processes side by side"
start=$SECONDS pids=()
for i in $(seq "$n"); do worker "$i" & pids+=($!); done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
echo "the chapters' runs are ready ($((SECONDS - start)) s)"
exit $status
