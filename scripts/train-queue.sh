#!/usr/bin/env bash
# Runs the training jobs of a queue file, at most JOBS at a time (one core each), each
# resumable: a run whose directory already holds a run continues with --resume, a finished
# run is skipped. Jobs of the queue that are already running (started by an earlier runner)
# are left alone and count against JOBS.
#   scripts/train-queue.sh QUEUE RUNS_DIR [JOBS]
# QUEUE: one job a line, "NAME TRAIN-ARGS..." (without --out); '#' starts a comment.
# "NAME --extend-from OTHER STEPS [ARGS]" lengthens a finished run: RUNS_DIR/OTHER is copied
# to RUNS_DIR/NAME once (OTHER itself is kept) and continued with --resume --extend-to STEPS
# ARGS (e.g. --extend-learning-rate 2.5e-5);
# while OTHER is still running, the queue waits for it (later lines wait too).
# Logs: RUNS_DIR/NAME/train.log. Binary: RUNS_DIR/bin/eddy-train (copied once, so that a
# rebuild of the tree cannot change a running job's program).
# EDDY_QUEUE_SHARED=1: JOBS counts every `eddy-train train` process on the machine (other
# queues' included), so that two queues with their own binaries share the cores.
set -uo pipefail
queue=$1
runs=$2
jobs=${3:-2}
mkdir -p "$runs/bin"
if [ ! -x "$runs/bin/eddy-train" ]; then
  cargo build --release -q -p eddy-trainer || exit 1
  cp target/release/eddy-train "$runs/bin/eddy-train"
  git rev-parse HEAD > "$runs/bin/REVISION"
fi
running() {
  if [ -n "${EDDY_QUEUE_SHARED:-}" ]; then pgrep -f "bin/eddy-train train" | wc -l; else pgrep -f "$runs/bin/eddy-train train" | wc -l; fi
}
is_running() { pgrep -f "eddy-train train.*(--out|--resume) $runs/$1( |\$)" >/dev/null; }
finished() { grep -q "\"step\":$(sed -n 's/.*"total_steps": *\([0-9]*\).*/\1/p' "$runs/$1/config.json")," "$runs/$1/eval.jsonl" 2>/dev/null; }
grep -v '^\s*#' "$queue" | grep -v '^\s*$' | while read -r name args; do
  dir="$runs/$name"
  # shellcheck disable=SC2086
  set -- $args
  if is_running "$name"; then echo "$(date -u +%T) $name: already running"; continue; fi
  if [ "${1:-}" = "--extend-from" ]; then
    if grep -q "\"step\":$3," "$dir/eval.jsonl" 2>/dev/null; then echo "$(date -u +%T) $name: finished"; continue; fi
    if [ ! -f "$dir/config.json" ] && is_running "$2"; then
      echo "$(date -u +%T) $name: waiting for $2 to finish"
      while is_running "$2"; do sleep 20; done
    fi
    if [ ! -f "$dir/config.json" ] && ! finished "$2"; then echo "$(date -u +%T) $name: $2 has not finished, skipped"; continue; fi
  elif [ -f "$dir/config.json" ] && finished "$name"; then echo "$(date -u +%T) $name: finished"; continue; fi
  while [ "$(running)" -ge "$jobs" ]; do sleep 20; done
  if [ "${1:-}" = "--extend-from" ]; then
    if [ ! -f "$dir/config.json" ]; then
      echo "$(date -u +%T) $name: copying $2"
      cp -a "$runs/$2" "$dir" || exit 1
    fi
    if grep -q "\"total_steps\": *$3," "$dir/config.json"; then
      echo "$(date -u +%T) $name: resuming (extended to $3 steps)"
      nohup "$runs/bin/eddy-train" train --resume "$dir" >> "$dir/train.log" 2>&1 &
    else
      echo "$(date -u +%T) $name: extending to $3 steps"
      nohup "$runs/bin/eddy-train" train --resume "$dir" --extend-to "$3" "${@:4}" >> "$dir/train.log" 2>&1 &
    fi
  elif [ -f "$dir/config.json" ]; then
    mkdir -p "$dir"
    echo "$(date -u +%T) $name: resuming"
    nohup "$runs/bin/eddy-train" train --resume "$dir" >> "$dir/train.log" 2>&1 &
  else
    mkdir -p "$dir"
    echo "$(date -u +%T) $name: starting"
    nohup "$runs/bin/eddy-train" train "$@" --out "$dir" >> "$dir/train.log" 2>&1 &
  fi
  sleep 5
done
wait
