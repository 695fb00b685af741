#!/usr/bin/env bash
# For information only, AFTER the choice (issue 13): how well validation predicted the test.
# Runs every validated snapshot of the given runs (every EVERY steps, and each run's last) on
# the test protocol (the paper's own scenarios: paper stream, seed 15, 500 per test case,
# compat mode; IQN adaptive, DQN greedy), then prints a table of each run's final snapshot
# and the Spearman rank correlation between validation and test success over all snapshots.
#   scripts/validation-vs-test.sh OUT.md EVERY RUN_DIR...
set -euo pipefail
cd "$(dirname "$0")/.."
out=$1; every=$2; shift 2
cargo build --release -q -p eddy-sim-cli
sim=target/release/eddy-sim
work=$(mktemp -d)
for run in "$@"; do
  n=$(basename "$run")
  algo=$(sed -n 's/.*"algo": *"\([a-z]*\)".*/\1/p' "$run/config.json" | head -n 1)
  last=$(tail -n 1 "$run/validation.jsonl" | sed -n 's/^{"step":\([0-9]*\),.*/\1/p')
  planners=()
  for snap in "$run"/snapshots/step-*.eddy; do
    step=$((10#$(basename "$snap" .eddy | sed 's/step-//')))
    if [ $((step % every)) -eq 0 ] || [ "$step" -eq "$last" ]; then
      if [ "$algo" = iqn ]; then planners+=(--planner "iqn:$snap,phi=adaptive"); else planners+=(--planner "dqn:$snap"); fi
    fi
  done
  echo "$n: ${#planners[@]} / 2 snapshots on the test protocol" >&2
  "$sim" eval --quiet "${planners[@]}" --case tc1 --case tc2 --stream paper --seed 15 --episodes 500 \
    --json "$work/$n.json" > /dev/null
done
python3 - "$work" "$out" "$@" <<'PY'
import json, os, re, sys
work, out, runs = sys.argv[1], sys.argv[2], sys.argv[3:]
def ranks(xs):
    order = sorted(range(len(xs)), key=lambda i: xs[i])
    r = [0.0] * len(xs); i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and xs[order[j + 1]] == xs[order[i]]: j += 1
        for k in range(i, j + 1): r[order[k]] = (i + j) / 2 + 1
        i = j + 1
    return r
def spearman(a, b):
    if not a: return float("nan")
    ra, rb = ranks(a), ranks(b); n = len(a)
    ma, mb = sum(ra) / n, sum(rb) / n
    cov = sum((x - ma) * (y - mb) for x, y in zip(ra, rb))
    va = sum((x - ma) ** 2 for x in ra) ** 0.5; vb = sum((y - mb) ** 2 for y in rb) ** 0.5
    return cov / (va * vb) if va and vb else float("nan")
pairs = {"TC1": [], "TC2": []}
rows = []
for run in runs:
    n = os.path.basename(run.rstrip("/"))
    val = {}
    for line in open(os.path.join(run, "validation.jsonl")):
        r = json.loads(line)
        for s in r["sets"]:
            pol = s["adaptive"] or s["greedy"]
            val[(r["step"], s["test_case"])] = pol["success_rate"]
    test = {}
    for e in json.load(open(os.path.join(work, n + ".json")))["summary"]:
        step = int(re.search(r"step-(\d+)\.eddy", e["planner"]).group(1))
        case = "TC1" if "Test Case 1" in e["case"] else "TC2"
        test[(step, case)] = (e["success"], e["out_of_bounds"])
    steps = sorted({s for s, _ in test})
    for s in steps:
        for c in ("TC1", "TC2"):
            if (s, c) in val: pairs[c].append((val[(s, c)], test[(s, c)][0]))
    f = steps[-1]
    rows.append((n, f, val.get((f, "TC1")), test[(f, "TC1")], val.get((f, "TC2")), test[(f, "TC2")]))
with open(out, "w") as o:
    o.write("| run | final step | TC1 validation | TC1 test success | TC1 test out of bounds | TC2 validation | TC2 test success | TC2 test out of bounds |\n|---|---:|---:|---:|---:|---:|---:|---:|\n")
    for n, f, v1, t1, v2, t2 in rows:
        v = lambda x: "-" if x is None else f"{x:.3f}"
        o.write(f"| {n} | {f} | {v(v1)} | {t1[0]:.3f} | {t1[1]:.3f} | {v(v2)} | {t2[0]:.3f} | {t2[1]:.3f} |\n")
    o.write("\n")
    for c in ("TC1", "TC2"):
        a = [p[0] for p in pairs[c]]; b = [p[1] for p in pairs[c]]
        o.write(f"Spearman rank correlation, validation vs test success, {c}: {spearman(a, b):.3f} over {len(a)} snapshots\n\n")
print(open(out).read())
PY
