#!/usr/bin/env bash
# The main job: the paper's Tables II and III for the eight planners of the paper
# (adaptive IQN, IQN phi 0.25/0.5/0.75/1.0, DQN, APF, BA) on both test cases, 500 scenarios
# each, eddy-sim's generator with seed 15, compat mode.
#
# Weights: weights/iqn.eddy and weights/dqn.eddy, our own trainer's. Where ../shared/reference
# is present, two more rows: the authors' pretrained IQN (adaptive) and DQN, converted at run
# time into target/authors-weights/ (never committed) and labelled AUTHORS. Without our
# weights (a tree before they were trained) the authors' stand in for all learned rows.
# Extra arguments go to `eddy-sim eval` (e.g. --episodes 100, --mode strict, --json out.json).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p eddy-sim
sim=target/release/eddy-sim
ref=../shared/reference
authors=()
if [ -d "$ref" ]; then
  mkdir -p target/authors-weights
  a_iqn=target/authors-weights/AUTHORS-iqn-seed3.eddy
  a_dqn=target/authors-weights/AUTHORS-dqn-seed3.eddy
  "$sim" weights import-json --arch iqn --input "$ref/iqn_seed3/iqn_seed3_weights.json" --out "$a_iqn" >/dev/null
  "$sim" weights import-json --arch dqn --input "$ref/dqn_seed3/dqn_seed3_weights.json" --out "$a_dqn" >/dev/null
  authors=(--planner "iqn:$a_iqn,phi=adaptive" --planner "dqn:$a_dqn")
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
exec "$sim" eval \
  --planner "iqn:$iqn,phi=adaptive" \
  --planner "iqn:$iqn,phi=0.25" --planner "iqn:$iqn,phi=0.5" \
  --planner "iqn:$iqn,phi=0.75" --planner "iqn:$iqn,phi=1.0" \
  --planner "dqn:$dqn" --planner apf --planner ba \
  "${authors[@]}" \
  --case tc1 --case tc2 --episodes 500 --seed 15 "$@"
