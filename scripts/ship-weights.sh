#!/usr/bin/env bash
# Ships trained weights (issue 5): ranks the runs of each learner by their training-time
# evaluation only (`eddy-train choose`), exports the best checkpoint of each to
# weights/iqn.eddy + iqn.json and weights/dqn.eddy + dqn.json, saves the rankings, every
# run's evaluation log (gzip) and the learning curves (the paper's Fig. 4), then draws the
# paper's Fig. 1 and Fig. 5 with the shipped weights into docs/.
# Usage: scripts/ship-weights.sh RUNS_DIR   (RUNS_DIR holds iqn-seed*, iqn-authors-seed*, dqn-seed*)
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:?usage: scripts/ship-weights.sh RUNS_DIR}
cargo build --release -q -p eddy-trainer -p eddy-sim
train=target/release/eddy-train
sim=target/release/eddy-sim
mkdir -p weights/runs docs
iqn_runs=$(ls -d "$runs"/iqn-*seed* | sort)
dqn_runs=$(ls -d "$runs"/dqn-seed* | sort)
"$train" choose $iqn_runs --out weights/iqn.eddy | tee weights/runs/choose-iqn.md
"$train" choose $dqn_runs --out weights/dqn.eddy | tee weights/runs/choose-dqn.md
for r in $iqn_runs $dqn_runs; do
  gzip -9 -c "$r/eval.jsonl" > "weights/runs/$(basename "$r")-eval.jsonl.gz"
  cp "$r/config.json" "weights/runs/$(basename "$r")-config.json"
done
"$train" curves $iqn_runs $dqn_runs --out weights/curves.png
# Fig. 1: the first Test Case 2 scenario (generator seed 15), every planner of the paper.
w=weights/iqn.eddy
"$sim" render --case tc2 --seed 15 --index 0 --out docs/fig1-tc2-trajectories.png \
  --planner "iqn:$w,phi=adaptive" --planner "iqn:$w,phi=0.25" --planner "iqn:$w,phi=0.5" \
  --planner "iqn:$w,phi=0.75" --planner "iqn:$w,phi=1.0" --planner dqn:weights/dqn.eddy \
  --planner apf --planner ba
# Fig. 5: the first decision (TC2, seed 15) where adaptive and greedy IQN choose differently.
hit=$(EDDY_SIM=$sim scripts/find-fig5-state.sh "$w" 20 80)
echo "$hit"
index=$(sed -n 's/^index \([0-9]*\) distribution \([0-9]*\):.*/\1/p' <<<"$hit")
step=$(sed -n 's/^index \([0-9]*\) distribution \([0-9]*\):.*/\2/p' <<<"$hit")
"$sim" render --case tc2 --seed 15 --index "$index" --planner "iqn:$w,phi=adaptive" \
  --distribution "$step" --out docs/fig5-return-distributions.png
