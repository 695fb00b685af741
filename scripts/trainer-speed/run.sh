#!/usr/bin/env bash
# The trainer against the authors' (issue 28 item 4), in one run, one thread each:
#   scripts/trainer-speed/run.sh AUTHORS_CHECKOUT [STEPS]
# AUTHORS_CHECKOUT: a checkout of RobustFieldAutonomyLab/Distributional_RL_Navigation (read
# only; nothing of it is copied into this repository). STEPS: 30000 by default (the paper's
# curriculum, learning from step 10000, evaluation off on both sides).
#
# Measures, in this order: the authors' IQN (train_IQN_model.py's IQNAgent and environment,
# IQNAgent.evaluation a no-op) and DQN (their vendored SB3, no evaluation environment), both
# with torch.set_num_threads(1) and timers patched in by authors_speed.py; eddy-train
# --algo iqn and --algo dqn with --profile and evaluation off, each on both gradient paths
# (burn's autodiff and the host passes), and --algo multi-iqn likewise; the trainer_floor
# example (the IQN gradient step on both paths against its multiply-adds at the rate of one
# 1024^3 multiply).
# Prints a Markdown table (steps/s before learning starts and while learning, wall clock
# and CPU time, ratios) and where each one's time goes. Raw outputs stay in $OUT
# (default /tmp/trainer-speed).
#
# The Python side lives in a venv ($EDDY_AUTHORS_VENV, default /work/venvs/authors), made
# here when missing: numpy 1.26.4, gym 0.19.0 (needs pip < 24.1 and old setuptools to
# install), torch 2.16.0 from PyPI (CPU use only; PyPI's wheel brings its CUDA libraries,
# about 4 GB), scipy, pandas, matplotlib.
#
# EDDY_SPEED_PAUSE=PATTERN: processes matching PATTERN (pkill -f) are stopped while
# measuring and continued afterwards, on any exit (e.g. '/work/runs/bin/eddy-train train').
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
checkout=$(cd "${1:?usage: run.sh AUTHORS_CHECKOUT [STEPS]}" && pwd)
steps=${2:-30000}
venv=${EDDY_AUTHORS_VENV:-/work/venvs/authors}
out=${OUT:-/tmp/trainer-speed}
mkdir -p "$out"
[ -f "$checkout/train_IQN_model.py" ] || { echo "$checkout: not a checkout of the authors' repository" >&2; exit 1; }

# 1. The authors' environment (idempotent).
py="$venv/bin/python"
check='import torch, gym, numpy, scipy, pandas, matplotlib; assert numpy.__version__ == "1.26.4" and gym.__version__ == "0.19.0"'
if ! [ -x "$py" ] || ! "$py" -c "$check" 2>/dev/null; then
  echo "setting up $venv" >&2
  python3 -m venv "$venv"
  "$py" -m pip install -q "pip<24.1"
  "$py" -m pip install -q "setuptools<66" "wheel<0.40" "numpy==1.26.4"
  "$py" -m pip install -q --no-build-isolation "gym==0.19.0"
  "$py" -m pip install -q "torch==2.16.0" scipy pandas matplotlib "numpy==1.26.4"
  "$py" -c "$check"
fi

# 2. Ours.
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$repo/target}
(cd "$repo" && cargo build --release -q -p eddy-trainer --bin eddy-train --example trainer_floor)
train="$CARGO_TARGET_DIR/release/eddy-train"
floor="$CARGO_TARGET_DIR/release/examples/trainer_floor"

# 3. Measure (one thread each).
if [ -n "${EDDY_SPEED_PAUSE:-}" ]; then
  trap 'pkill -CONT -f "$EDDY_SPEED_PAUSE" || true' EXIT INT TERM
  pkill -STOP -f "$EDDY_SPEED_PAUSE" || true
fi
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 RAYON_NUM_THREADS=1
{ date -u +"date %Y-%m-%dT%H:%M:%SZ"; echo "cpu $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //')";
  echo "load_before $(cut -d' ' -f1-3 /proc/loadavg)"; echo "git $(git -C "$repo" rev-parse --short HEAD)"; } > "$out/machine.txt"
for algo in iqn dqn; do
  echo "authors $algo, $steps steps" >&2
  "$py" "$here/authors_speed.py" "$checkout" "$algo" "$steps" > "$out/authors-$algo.json" 2> "$out/authors-$algo.err"
  echo "load_after_authors_$algo $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/machine.txt"
done
# Both gradient paths (--gradient burn: burn's autodiff, the path before issue 28 item 4's
# host passes; --gradient host: the default of new runs), one after the other per learner.
for algo in iqn dqn; do
  for path in burn host; do
    echo "eddy-train $algo --gradient $path, $steps steps" >&2
    rm -rf "$out/run-$algo-$path"
    "$train" train --algo "$algo" --gradient "$path" --steps "$steps" --eval-every 1000000000 \
      --checkpoint-every 1000000000 --quiet --profile --out "$out/run-$algo-$path" 2> "$out/eddy-$algo-$path.txt"
    echo "load_after_eddy_${algo}_$path $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/machine.txt"
  done
done
# The multi-vessel IQN (ours only: the authors' multi-vessel trainer is not timed here),
# $MULTI_STEPS (20000) steps of the authors' multi-vessel curriculum, learning from 2,000.
for path in burn host; do
  echo "eddy-train multi-iqn --gradient $path, ${MULTI_STEPS:-20000} steps" >&2
  rm -rf "$out/run-multi-iqn-$path"
  "$train" train --algo multi-iqn --gradient "$path" --steps "${MULTI_STEPS:-20000}" --eval-every 1000000000 \
    --checkpoint-every 1000000000 --quiet --profile --out "$out/run-multi-iqn-$path" 2> "$out/eddy-multi-iqn-$path.txt"
  echo "load_after_eddy_multi_iqn_$path $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/machine.txt"
done
echo "trainer_floor" >&2
"$floor" 3 > "$out/floor.txt"
echo "load_after_floor $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/machine.txt"
if [ -n "${EDDY_SPEED_PAUSE:-}" ]; then
  pkill -CONT -f "$EDDY_SPEED_PAUSE" || true
  trap - EXIT INT TERM
fi

# 4. The tables.
python3 "$here/summarise.py" "$out"
