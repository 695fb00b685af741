#!/usr/bin/env bash
# The main job: the paper's Tables II and III on the paper's own scenarios (the paper stream:
# numpy RandomState(15) as the authors' run_experiments.py uses it, Test Case 2 = resets
# 0..499, Test Case 1 = resets 500..999), 500 per test case, compat mode, each Table II row
# beside the paper's published numbers.
#
# Rows: our trained planners first (weights/iqn.eddy: adaptive and phi 0.25/0.5/0.75/1.0;
# weights/dqn.eddy; APF; BA), then, where ../shared/reference is present, the authors'
# pretrained IQN (the same five risk settings) and DQN, converted at run time into
# target/authors-weights/ (never committed) and labelled AUTHORS. Without our weights (a tree
# before they were trained) the authors' stand in for every learned row.
# Extra arguments go to `eddy-sim eval` (e.g. --mode strict, --json out.json).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p eddy-sim-cli
sim=target/release/eddy-sim
ref=../shared/reference
iqn_rows() { local w=$1; echo "--planner iqn:$w,phi=adaptive --planner iqn:$w,phi=0.25 --planner iqn:$w,phi=0.5 --planner iqn:$w,phi=0.75 --planner iqn:$w,phi=1.0"; }
authors=()
if [ -d "$ref" ]; then
  mkdir -p target/authors-weights
  a_iqn=target/authors-weights/AUTHORS-iqn.eddy
  a_dqn=target/authors-weights/AUTHORS-dqn.eddy
  "$sim" weights import-json --arch iqn --input "$ref/iqn_seed3/iqn_seed3_weights.json" --out "$a_iqn" 2>/dev/null
  "$sim" weights import-json --arch dqn --input "$ref/dqn_seed3/dqn_seed3_weights.json" --out "$a_dqn" 2>/dev/null
  read -ra authors <<< "$(iqn_rows "$a_iqn") --planner dqn:$a_dqn"
fi
iqn=weights/iqn.eddy
dqn=weights/dqn.eddy
if [ ! -f "$iqn" ] || [ ! -f "$dqn" ]; then
  if [ ${#authors[@]} -eq 0 ]; then
    echo "no weights/iqn.eddy + weights/dqn.eddy and no $ref to take the authors' weights from" >&2
    exit 1
  fi
  echo "using the AUTHORS' pretrained weights for every learned row (weights/ has none of ours)" >&2
  iqn=$a_iqn
  dqn=$a_dqn
  authors=()
fi
read -ra ours <<< "$(iqn_rows "$iqn") --planner dqn:$dqn --planner apf --planner ba"
exec "$sim" eval "${ours[@]}" "${authors[@]}" \
  --case tc1 --case tc2 --episodes 500 --stream paper --seed 15 "$@"
