#!/usr/bin/env bash
# Issue 19: every risk measure at a few parameters, fixed and adaptive, for the authors'
# network and ours, on the validation scenarios (to choose a rule) and on the paper's own
# scenarios (reported once, for information); both test cases, compat and strict. Writes the
# tables into RESULTS.md (between its risk-table markers) and the figure of the distorted
# fraction sets (docs/risk-fractions.svg).
#
#   scripts/risk-table.sh [OUT_DIR]        (default target/risk-table; JSON per run there)
#
# The paper's scenarios: `--case tc1|tc2 --stream paper --seed 15`, 500 each. Validation:
# scripts/validation-sets.sh OUT_DIR/val 101 (the paper stream at seed 101). The authors'
# weights are converted from ../shared/reference at run time (never committed); ours are
# weights/iqn.eddy (override with EDDY_RISK_OURS=path). eddy-sim runs with its default thread
# count. Prints the time each step took. Needs python3 (standard library only).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/risk-table}
start=$SECONDS
step() { echo "== risk-table: $* ($(( SECONDS - start )) s)" >&2; }

cargo build --release -q -p eddy-sim-cli
sim=${CARGO_TARGET_DIR:-target}/release/eddy-sim
ref=../shared/reference
mkdir -p "$out"

# The rules: each measure fixed at a few parameters (the IQN paper's among them), and
# adaptive from NEAR at an obstacle to FAR (neutral) from 10 m on. cvar:0..1 is the paper's.
rules=(
  cvar:1 cvar:0.5 cvar:0.25
  wang:0.75 wang:-0.25 wang:-0.75 wang:-1.5
  cpw:0.71 cpw:0.5
  pow:-1 pow:-2
  cvar:0..1 wang:-0.75..0 wang:-1.5..0 cpw:0.5..1 pow:-2..0 pow:-4..0
)

nets=()
if [ -d "$ref" ]; then
  mkdir -p target/authors-weights
  authors=target/authors-weights/AUTHORS-iqn.eddy
  "$sim" weights import-json --arch iqn --input "$ref/iqn_seed3/iqn_seed3_weights.json" --out "$authors" 2>/dev/null
  nets+=("authors=$authors")
else
  echo "no $ref: the authors' network is left out" >&2
fi
ours=${EDDY_RISK_OURS:-weights/iqn.eddy}
if [ -f "$ours" ]; then
  nets+=("ours=$ours")
else
  echo "no $ours: our network is left out" >&2
fi
[ ${#nets[@]} -gt 0 ] || { echo "no network to evaluate" >&2; exit 1; }

step "validation scenarios (seed 101)"
scripts/validation-sets.sh "$out/val" 101

for entry in "${nets[@]}"; do
  net=${entry%%=*}
  weights=${entry#*=}
  planners=()
  for r in "${rules[@]}"; do planners+=(--planner "iqn:$weights,risk=$r"); done
  for mode in compat strict; do
    for case in tc1 tc2; do
      step "$net, validation $case, $mode"
      "$sim" eval "${planners[@]}" --scenarios "$out/val/val-$case-seed101.json" --mode "$mode" \
        --quiet --json "$out/$net-val-$case-$mode.json" > /dev/null
      step "$net, test $case, $mode"
      "$sim" eval "${planners[@]}" --case "$case" --episodes 500 --stream paper --seed 15 --mode "$mode" \
        --quiet --json "$out/$net-test-$case-$mode.json" > /dev/null
    done
  done
done

step "tables -> RESULTS.md"
python3 scripts/risk-table.py "$out" --results RESULTS.md > "$out/risk-table.md"
step "figure -> docs/risk-fractions.svg"
fixed=()
for r in "${rules[@]}"; do fixed+=(--risk "$r"); done
"$sim" risk-figure "${fixed[@]}" --out docs/risk-fractions.svg
step "done: $out/risk-table.md, RESULTS.md, docs/risk-fractions.svg"
