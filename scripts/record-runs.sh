#!/usr/bin/env bash
# Copies the records of training runs into the repository (weights/README.md: every
# candidate's record is kept): each run's config.json, eval.jsonl, validation.jsonl,
# validated snapshots (snapshots/*.eddy) and its train.log (gzip); never checkpoints.
#   scripts/record-runs.sh RUNS_DIR DEST NAME...     e.g. /work/runs weights/runs/issue28 dqn-seed2
set -euo pipefail
runs=${1:?usage: record-runs.sh RUNS_DIR DEST NAME...}
dest=${2:?usage: record-runs.sh RUNS_DIR DEST NAME...}
shift 2
for name in "$@"; do
  src="$runs/$name"
  [ -f "$src/config.json" ] || { echo "$src: not a run directory" >&2; exit 1; }
  mkdir -p "$dest/$name"
  for f in config.json eval.jsonl validation.jsonl; do
    if [ -f "$src/$f" ]; then cp "$src/$f" "$dest/$name/$f"; fi
  done
  if [ -d "$src/snapshots" ]; then
    mkdir -p "$dest/$name/snapshots"
    cp "$src"/snapshots/*.eddy "$dest/$name/snapshots/" 2>/dev/null || true
  fi
  if [ -f "$src/train.log" ]; then gzip -9 -c "$src/train.log" > "$dest/$name/train.log.gz"; fi
  echo "$name: $(ls "$dest/$name/snapshots" 2>/dev/null | wc -l) snapshots"
done
