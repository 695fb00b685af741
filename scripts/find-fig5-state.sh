#!/usr/bin/env bash
# Finds a decision where adaptive and greedy (phi = 1) IQN choose differently, for the
# paper's Fig. 5: walks the paper's first Test Case 2 scenarios (paper stream, seed 15) and the decisions
# of adaptive IQN in each, and prints the first hit's --index and --distribution values.
# Usage: scripts/find-fig5-state.sh WEIGHTS.eddy [MAX_SCENARIOS] [MAX_STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
w=$1; max_sc=${2:-20}; max_steps=${3:-60}
sim=${EDDY_SIM:-target/release/eddy-sim}
out=$(mktemp -d)
for i in $(seq 0 $((max_sc - 1))); do
  for s in $(seq 0 $((max_steps - 1))); do
    line=$("$sim" render --case tc2 --seed 15 --index "$i" --planner "iqn:$w,phi=adaptive" \
      --distribution "$s" --out "$out/d.png" 2>&1) || break
    # "... action A (greedy phi = 1 would take G); ..."
    a=$(sed -n 's/.*, action \([0-9]\) (greedy phi = 1 would take \([0-9]\)).*/\1 \2/p' <<<"$line")
    [ -n "$a" ] || break
    set -- $a
    if [ "$1" != "$2" ]; then
      echo "index $i distribution $s: $line"
      exit 0
    fi
  done
done
echo "no differing decision found" >&2
exit 1
