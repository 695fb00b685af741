#!/usr/bin/env bash
# Copies what a fresh machine needs to keep the results of the training runs in RUNS_DIR into
# weights/runs/archive/RUN/: config.json, the training-evaluation, validation and training logs
# (gzip) and every validated snapshot (.eddy, 143 KB each for IQN). Not the checkpoints (215 MB
# each, with the replay buffer): a run whose checkpoint is lost restarts, it does not resume.
#   scripts/archive-runs.sh RUNS_DIR
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:?usage: scripts/archive-runs.sh RUNS_DIR}
for r in "$runs"/iqn-* "$runs"/dqn-*; do
  [ -f "$r/config.json" ] || continue
  out=weights/runs/archive/$(basename "$r")
  mkdir -p "$out"
  cp "$r/config.json" "$out/config.json"
  for log in eval.jsonl validation.jsonl train.log; do
    if [ -f "$r/$log" ]; then gzip -9 -c "$r/$log" > "$out/$log.gz"; fi
  done
  if [ -d "$r/snapshots" ]; then
    mkdir -p "$out/snapshots"
    cp "$r"/snapshots/*.eddy "$out/snapshots/"
  fi
  echo "$out: $(ls "$out/snapshots" 2>/dev/null | wc -l) snapshots"
done
