#!/usr/bin/env bash
# Runs the training jobs of a queue file two at a time (one core each), each resumable:
# a run whose directory already holds a run continues with --resume, a finished run is skipped.
#   scripts/train-queue.sh QUEUE RUNS_DIR [JOBS]
# QUEUE: one job a line, "NAME TRAIN-ARGS..." (without --out); '#' starts a comment.
# Logs: RUNS_DIR/NAME/train.log. Binary: RUNS_DIR/bin/eddy-train (copied once, so that a
# rebuild of the tree cannot change a running job's program).
set -euo pipefail
queue=$1
runs=$2
jobs=${3:-2}
mkdir -p "$runs/bin"
if [ ! -x "$runs/bin/eddy-train" ]; then
  cargo build --release -q -p eddy-trainer
  cp target/release/eddy-train "$runs/bin/eddy-train"
  git rev-parse HEAD > "$runs/bin/REVISION"
fi
one() {
  local name=$1; shift
  local dir="$runs/$name"
  mkdir -p "$dir"
  if [ -f "$dir/config.json" ]; then
    if grep -q '"step":3000000' "$dir/eval.jsonl" 2>/dev/null; then echo "$name: finished"; return 0; fi
    echo "$name: resuming"
    "$runs/bin/eddy-train" train --resume "$dir" >> "$dir/train.log" 2>&1
  else
    echo "$name: starting"
    "$runs/bin/eddy-train" train "$@" --out "$dir" >> "$dir/train.log" 2>&1
  fi
  echo "$name: done (rc $?)"
}
export -f one
export runs
grep -v '^\s*#' "$queue" | grep -v '^\s*$' | xargs -P "$jobs" -L 1 bash -c 'one "$@"' _
