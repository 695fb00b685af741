#!/usr/bin/env bash
# The main job: the paper's Tables II and III for the eight planners of the paper
# (adaptive IQN, IQN phi 0.25/0.5/0.75/1.0, DQN, APF, BA) on both test cases, 500 scenarios
# each, eddy-sim's generator with seed 15, compat mode.
#
# Weights: weights/iqn.eddy and weights/dqn.eddy (our own trainer's) when they exist;
# otherwise the authors' pretrained networks from ../shared/reference, converted at run
# time into target/authors-weights/ (never committed) and labelled as the authors'.
# Extra arguments go to `eddy-sim eval` (e.g. --episodes 100, --mode strict, --json out.json).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p eddy-sim
sim=target/release/eddy-sim
iqn=weights/iqn.eddy
dqn=weights/dqn.eddy
if [ ! -f "$iqn" ] || [ ! -f "$dqn" ]; then
  ref=../shared/reference
  if [ ! -d "$ref" ]; then
    echo "no weights/iqn.eddy + weights/dqn.eddy and no $ref to convert the authors' weights from" >&2
    exit 1
  fi
  mkdir -p target/authors-weights
  iqn=target/authors-weights/authors-iqn-seed3.eddy
  dqn=target/authors-weights/authors-dqn-seed3.eddy
  "$sim" weights import-json --arch iqn --input "$ref/iqn_seed3/iqn_seed3_weights.json" --out "$iqn"
  "$sim" weights import-json --arch dqn --input "$ref/dqn_seed3/dqn_seed3_weights.json" --out "$dqn"
  echo "using the AUTHORS' pretrained weights (weights/ has none of ours yet)" >&2
fi
exec "$sim" eval \
  --planner "iqn:$iqn,phi=adaptive" \
  --planner "iqn:$iqn,phi=0.25" --planner "iqn:$iqn,phi=0.5" \
  --planner "iqn:$iqn,phi=0.75" --planner "iqn:$iqn,phi=1.0" \
  --planner "dqn:$dqn" --planner apf --planner ba \
  --case tc1 --case tc2 --episodes 500 --seed 15 "$@"
