#!/usr/bin/env bash
# Stop the MuJoCo sweep without losing what its runs have done, before a session ends:
#
#     sweeps/park.sh && git add results/full/*/*.ckpt results/full/*/*.ckpt.machine && git commit -m "Park the sweep"
#
# A fresh clone has none of the files git ignores, so a run stopped midway would start again from
# zero there. This script stops the workers (sweeps/mujoco.sh) of every run being executed, so
# that they start nothing more; waits for each run to write its next checkpoint (at most five
# minutes apart, cnaplib/checkpoints.py); stops the run right after; and lists the checkpoints.
# Committed, they travel with the repository, and the next worker to take each run resumes it,
# bit for bit, as long as the library's fingerprint has not changed. A run that writes no
# checkpoint (sb3-*, Stable-Baselines3's PPO) is stopped at once and starts again later.
#
#     sweeps/park.sh --results DIR   # the results folder whose runs to park (default: results/full)
#     sweeps/park.sh --timeout S     # stop a run with no new checkpoint after S seconds (default 900)
set -uo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
results="$repo/results/full" timeout=900
while [ $# -gt 0 ]; do
  case "$1" in
    --results) results="$2"; shift 2 ;;
    --timeout) timeout="$2"; shift 2 ;;
    *) echo "sweeps/park.sh: unknown argument '$1' (allowed: --results DIR, --timeout S)" >&2; exit 2 ;;
  esac
done
[[ "$timeout" =~ ^[0-9]+$ ]] || { echo "sweeps/park.sh: --timeout must be a whole number of seconds, got '$timeout'" >&2; exit 2; }
[ -d "$results" ] || { echo "sweeps/park.sh: --results '$results' is not a folder" >&2; exit 2; }

stamp() { stat -c %y "$1" 2>/dev/null || echo none; }  # a checkpoint's modification time, to the nanosecond
alive() { local state; state=$(ps -o stat= -p "$1" 2>/dev/null) && [[ "$state" != Z* ]]; }  # a zombie has ended
stop() {  # end process $1, and wait until it has gone
  kill -TERM "$1" 2>/dev/null
  for _ in $(seq 30); do alive "$1" || return 0; sleep 1; done
  kill -KILL "$1" 2>/dev/null
}

declare -A pid_of=() before=()
for lock in "$results"/*/*.lock; do
  [ -f "$lock" ] || continue
  pid=$(cat "$lock" 2>/dev/null)
  [ -n "$pid" ] && alive "$pid" || continue  # a claim left by a dead process
  run="${lock%.lock}"
  worker=$(ps -o ppid= -p "$pid" | tr -d ' ')
  # -ww: ps would cut the command line at the terminal width, and with it the script name
  if [ -n "$worker" ] && ps -ww -o args= -p "$worker" | grep -q 'mujoco\.sh'; then
    kill -TERM "$worker" 2>/dev/null  # the worker loop: it would take the next run
  fi
  case "$(basename "$run")" in
    sb3-*) stop "$pid"; echo "stopped $(basename "$run") (it writes no checkpoint: it starts again later)" ;;
    *) pid_of[$run]=$pid; before[$run]=$(stamp "$run.ckpt")
       echo "waiting for the next checkpoint of $(basename "$run") (process $pid)" ;;
  esac
done

[ ${#pid_of[@]} -eq 0 ] && echo "no run with a checkpoint is being executed under $results"
start=$SECONDS parked=0
while [ ${#pid_of[@]} -gt 0 ]; do
  for run in "${!pid_of[@]}"; do
    pid=${pid_of[$run]}
    if [ "$(stamp "$run.ckpt")" != "${before[$run]}" ] || ! alive "$pid" \
        || [ $((SECONDS - start)) -ge "$timeout" ]; then
      stop "$pid"
      unset "pid_of[$run]"
      if [ -f "$run.json" ]; then echo "finished $(basename "$run") (its result is written)"
      elif [ -f "$run.ckpt" ]; then echo "parked $run.ckpt ($(du -h "$run.ckpt" | cut -f1))"; parked=1
      else echo "stopped $(basename "$run") with no checkpoint (it starts again later)"; fi
    fi
  done
  sleep 1
done
for record in "$results"/*/*.ckpt.machine; do  # a stopped worker leaves the record of a run with no checkpoint
  [ -f "$record" ] && [ ! -f "${record%.machine}" ] && rm -f "$record"
done
[ "$parked" = 1 ] && echo "commit the checkpoints and the machine each was written on: git add $results/*/*.ckpt $results/*/*.ckpt.machine"
exit 0
