#!/usr/bin/env bash
# One worker of the full-budget MuJoCo sweep (figures 4.4.2-4.4.4). Start two, a few seconds apart,
# one per core:
#
#     nohup sweeps/mujoco.sh > sweep-A.log 2>&1 &
#     nohup sweeps/mujoco.sh > sweep-B.log 2>&1 &
#
# Each worker repeatedly takes the first run id in sweeps/mujoco-order.txt (read afresh every time,
# so the order can be changed while it runs) that has no result in results/full/ and no live
# claim, and runs it with `python -m cnaplib reproduce`, which claims it, checkpoints it every five
# minutes and writes its result. A run stopped midway is continued from its checkpoint by the next
# worker that takes it. The runs execute from a git worktree of the commit the first worker
# started at ($SWEEP_WORKTREE, default /tmp/cnap-sweep-<commit>), so editing the library while the
# sweep runs changes nothing under it; a checkpoint only resumes under the code that wrote it.
#
# A checkpoint also resumes only on the kind of machine that wrote it: a run begun on one kind and
# finished on another would record only the second and repeat on neither (cnaplib/experiments/
# hardware.py). The worker writes the machine's arithmetic probe beside each run it starts
# (<run_id>.ckpt.machine, committed with the checkpoint by park.sh's instructions) and passes over
# a run whose checkpoint was written on another kind (or does not say where), leaving it for a
# session on that kind; SWEEP_RESTART_OTHER_MACHINE=1 instead sets such a checkpoint aside
# (<run_id>.ckpt.other-machine) and starts the run afresh.
#
#     sweeps/mujoco.sh --after PID     # wait for process PID to end first
#     sweeps/mujoco.sh --dry-run       # print the next run and stop
#     sweeps/mujoco.sh --until 20:20   # start no run that park.sh cannot park and that would not
#                                      # end by then (a `date -d` time; sweeps/fits.py decides)
#
# To stop the sweep without losing work (before a session ends): sweeps/park.sh, then commit the
# checkpoints it lists.
set -uo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
after="" dry="" until=""
while [ $# -gt 0 ]; do
  case "$1" in
    --after) after="$2"; shift 2 ;;
    --dry-run) dry=1; shift ;;
    --until) until="$2"; shift 2 ;;
    *) echo "sweeps/mujoco.sh: unknown argument '$1' (allowed: --after PID, --dry-run, --until TIME)" >&2; exit 2 ;;
  esac
done
if [ -n "$until" ]; then
  deadline=$(date -d "$until" +%s 2>/dev/null) || {
    echo "sweeps/mujoco.sh: --until '$until' is not a time that 'date -d' reads (e.g. 20:20, or '2026-12-24 20:20')" >&2; exit 2; }
  [ "$deadline" -gt "$(date +%s)" ] || { echo "sweeps/mujoco.sh: --until '$until' is already past" >&2; exit 2; }
fi
order="$repo/sweeps/mujoco-order.txt" results="$repo/results" python="$repo/.venv/bin/python"
[ -x "$python" ] || { echo "sweeps/mujoco.sh: $python is missing: run 'make venv' first" >&2; exit 2; }
worktree="${SWEEP_WORKTREE:-/tmp/cnap-sweep-$(git -C "$repo" rev-parse --short HEAD)}"
if [ -z "$dry" ] && [ ! -d "$worktree" ]; then
  git -C "$repo" worktree add --detach "$worktree" HEAD >/dev/null || exit 1
fi
[ -n "$after" ] && while kill -0 "$after" 2>/dev/null; do sleep 30; done
export MUJOCO_GL=egl CNAP_THREADS=1 OMP_NUM_THREADS=1
probe=$("$python" -c 'from cnaplib.experiments.hardware import arithmetic_probe; print(arithmetic_probe())') || exit 1

experiment_of() {
  case "$1" in *-Swimmer-v5-*) echo figure-4.4.2 ;; *-HalfCheetah-v5-*) echo figure-4.4.3 ;; *) echo figure-4.4.4 ;; esac
}
same_machine() {  # whether checkpoint $1 is absent, or was written on a machine with this one's probe
  [ ! -f "$1" ] || [ "$(cat "$1.machine" 2>/dev/null)" = "$probe" ]
}
next_run() {  # the first id of the order with no result and no live claim
  local id exp pid
  while read -r id; do
    [ -z "$id" ] && continue
    exp=$(experiment_of "$id")
    [ -f "$results/full/$exp/$id.json" ] && continue
    pid=$(cat "$results/full/$exp/$id.lock" 2>/dev/null)
    [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null && continue
    if [ -n "$until" ] && ! "$python" "$repo/sweeps/fits.py" "$id" $((deadline - $(date +%s))) "$probe"; then
      continue  # it could not be parked, and would not end in time
    fi
    if ! same_machine "$results/full/$exp/$id.ckpt"; then
      [ "${SWEEP_RESTART_OTHER_MACHINE:-}" = 1 ] || continue
      # a dry run only says what it would do: it sets nothing aside
      [ -n "$dry" ] || mv "$results/full/$exp/$id.ckpt" "$results/full/$exp/$id.ckpt.other-machine"
    fi
    echo "$id"; return
  done < "$order"
}

while true; do
  id=$(next_run)
  [ -z "$id" ] && { echo "$(date -u +%FT%T) nothing left in $order"; exit 0; }
  exp=$(experiment_of "$id")
  if [ -n "$dry" ]; then echo "next: $exp $id (from $worktree)"; exit 0; fi
  echo "$(date -u +%FT%T) start $exp $id"
  ckpt="$results/full/$exp/$id.ckpt"
  echo "$probe" > "$ckpt.machine"
  (cd "$worktree" && "$python" -m cnaplib reproduce "$exp" --budget full --runs "$id" --results-dir "$results" --quiet)
  echo "$(date -u +%FT%T) end $exp $id rc=$?"
  # finished: no checkpoint to describe; refused because another worker had just claimed it: that one's
  pid=$(cat "$results/full/$exp/$id.lock" 2>/dev/null)
  [ -f "$ckpt" ] || { [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; } || rm -f "$ckpt.machine"
  sleep 5  # a run refused at once (claimed meanwhile, say) must not spin
done
