#!/usr/bin/env bash
# The validation scenarios of issue 13: drawn exactly like the paper's test (the paper stream:
# numpy RandomState(SEED), Test Case 2 = resets 0..499, Test Case 1 = resets 500..999; start
# (5,5), goal (45,45), heading pi/4, speed 0, N = 5, boundary on) at a seed that is neither the
# test's (15) nor the public files' (2026). Models are chosen on these, never on the test.
#   scripts/validation-sets.sh [OUT_DIR] [SEED]     (default: target/validation, 101)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/validation}
seed=${2:-101}
if [ "$seed" = 15 ] || [ "$seed" = 2026 ]; then
  echo "seed $seed is a test seed; validation must use another" >&2
  exit 1
fi
cargo build --release -q -p eddy-sim-cli
mkdir -p "$out"
for case in tc1 tc2; do
  "${CARGO_TARGET_DIR:-target}"/release/eddy-sim scenarios --case "$case" --stream paper --seed "$seed" --episodes 500 \
    --out "$out/val-$case-seed$seed.json"
done
