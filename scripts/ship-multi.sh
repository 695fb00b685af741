#!/usr/bin/env bash
# Ships our multi-vessel IQN (issue 30 part 4), by validation only: `eddy-train choose` over
# every validated snapshot of every multi-iqn-* run in RUNS_DIR (and each run's means of its
# last 5 and last 9), key: the adaptive policy's success on the validation file (all vessels
# at their goals, the five schedules pooled), with candidates within ENERGY_TIE (default
# 0.015) of the best success ordered by energy; then the best 20 validated again on two
# independent files (seed 202, 20 episodes a schedule, and seed 505, 100 a schedule) and
# ranked by the same key over all three files pooled (700 episodes). Writes
# weights/multi-iqn.eddy (+ .json: which run and snapshot, its figures), the rankings
# (weights/runs/choose-multi-iqn.md, .json.gz), every run's record (weights/runs/issue30/RUN/:
# configuration, logs, snapshots) and the learning curves (weights/curves-multi.png). The test
# is not run here (`scripts/paper-tables.sh --multi`).
#   scripts/ship-multi.sh RUNS_DIR [VALIDATION_DIR]
# VALIDATION_DIR (default /work/runs/validation-multi) holds val-multi-seed101.json (the runs'
# own --validate file); val-multi-seed202.json and val-multi-seed505.json are made here when
# missing (`eddy-sim scenarios --multi --seed 202 --episodes 20`, `... --seed 505 --episodes
# 100`).
# The rule's history (RESULTS 6.4). Session 14 fixed: --average 5, confirm on seed 202 alone
# (200 episodes pooled), ENERGY_TIE 0.03 (one standard error of a success rate near 0.75 over
# 200 episodes). Its choice, tested once in session 15, was level or ahead on validation on
# the middle schedules and behind on the test: 200 episodes could not tell the candidates
# apart. Session 16 fixed the present rule before any result of its runs was seen: 700
# pooled episodes, ENERGY_TIE 0.015 (one standard error of a success rate near 0.85 over
# 700), and the mean of the last 9 snapshots as a second averaged candidate per run.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:?usage: scripts/ship-multi.sh RUNS_DIR [VALIDATION_DIR]}
val=${2:-/work/runs/validation-multi}
tie=${ENERGY_TIE:-0.015}
# Two builds, not one: built together, the two binaries unify features and rebuild everything.
cargo build --release -q -p eddy-trainer
cargo build --release -q -p eddy-sim-cli
train=target/release/eddy-train
sim=target/release/eddy-sim
confirm=()
for pair in 202:20 505:100; do
  file="$val/val-multi-seed${pair%%:*}.json"
  if [ ! -f "$file" ]; then
    mkdir -p "$val"
    "$sim" scenarios --multi --seed "${pair%%:*}" --episodes "${pair##*:}" --out "$file"
  fi
  confirm+=("$file")
done
candidates=()
for r in "$runs"/multi-iqn-*; do
  if [ -s "$r/validation.jsonl" ]; then candidates+=("$r"); fi
done
if [ ${#candidates[@]} -eq 0 ]; then
  echo "error: no multi-iqn-* run with a validation.jsonl in $runs" >&2
  exit 1
fi
for r in "${candidates[@]}"; do
  if [ ! -s "$r/eval.jsonl" ]; then echo "error: $r/eval.jsonl is missing" >&2; exit 1; fi
done
mkdir -p weights/runs/issue30
"$train" choose "${candidates[@]}" --average 5 9 --top 10 --confirm "${confirm[@]}" --confirm-top 20 \
  --energy-tie "$tie" --json weights/runs/choose-multi-iqn.json --out weights/multi-iqn.eddy \
  | tee weights/runs/choose-multi-iqn.md
gzip -9 -f weights/runs/choose-multi-iqn.json
names=()
for r in "${candidates[@]}"; do names+=("$(basename "$r")"); done
scripts/record-runs.sh "$runs" weights/runs/issue30 "${names[@]}"
"$train" curves "${candidates[@]}" --out weights/curves-multi.png
echo "shipped weights/multi-iqn.eddy ($(sha256sum weights/multi-iqn.eddy | cut -c1-16)...); the test, once: scripts/paper-tables.sh --multi"
