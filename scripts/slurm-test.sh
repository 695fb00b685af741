#!/usr/bin/env bash
# A real Slurm (issue 18): installs Debian's slurmctld, slurmd and munge where missing,
# starts a one-node cluster on this machine (127.0.0.1; its own munge key and socket, its
# own configuration, state and spool directories under one temporary directory, its own
# ports), and runs eddy's array jobs on it:
#
#   1. `eddy-sim cluster --shards 4 --slurm`: a 4-task array of `eddy-sim eval --shard I/4`,
#      waited for, merged with `eddy-sim merge --expect` against the unsharded run (every
#      value bit for bit but the wall-clock decision times);
#   2. `eddy-train sweep --slurm`: a 2-task array of short training runs; task 1 is killed
#      with scancel after its second checkpoint and requeued with `scontrol requeue`; it
#      resumes from its checkpoint, and both runs' exported weights (SHA-256) and evaluation
#      logs (without wall-clock fields) equal those of uninterrupted runs outside Slurm.
#
# Then it cancels what is left of its jobs and stops the three daemons it started (by their
# PIDs). slurmd tracks only what its own slurmstepd started (proctrack/linuxproc, no cgroups,
# no PAM): it cannot kill or adopt other processes of the machine. No systemd needed: the
# daemons run in the foreground as children of this script.
#
# Needs root (or sudo) for apt-get and the daemons. Usage: scripts/slurm-test.sh
# (EDDY_SLURM_KEEP=1 keeps the temporary directory, its path is printed; EDDY_SLURM_PREBUILT=1
# uses the binaries already in the target directory instead of building). Measured figures:
# BENCHMARKS.md, "Running on a cluster".
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD
now() { echo $(($(date +%s%N) / 1000000)); } # milliseconds
secs() { local d=$(($(now) - $1)); printf '%d.%d' $((d / 1000)) $((d % 1000 / 100)); } # seconds since $1
t0=$(now)
say() { echo "== slurm-test ($(secs "$t0") s): $*" >&2; }
fail() { say "FAILED: $*"; exit 1; }

sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"

# ---- install --------------------------------------------------------------------------
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null \
  || ! command -v sbatch >/dev/null; then
  say "installing slurmctld slurmd slurm-client munge (Debian packages)"
  # The packages' scripts must not start system daemons: a policy-rc.d that forbids it, for
  # the duration of the install only, where none is there already (containers have one).
  added_policy=""
  if [ ! -e /usr/sbin/policy-rc.d ]; then
    printf '#!/bin/sh\nexit 101\n' | $sudo tee /usr/sbin/policy-rc.d >/dev/null
    $sudo chmod +x /usr/sbin/policy-rc.d
    added_policy=1
  fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq slurmctld slurmd slurm-client munge >/dev/null
  [ -z "$added_policy" ] || $sudo rm -f /usr/sbin/policy-rc.d
fi
say "$(slurmctld -V), $(munged -V 2>&1 | awk '{print $1; exit}')"
t_install=$(secs "$t0"); t1=$(now)

# ---- build ----------------------------------------------------------------------------
bin="${CARGO_TARGET_DIR:-$repo/target}/release"
if [ "${EDDY_SLURM_PREBUILT:-0}" = "1" ]; then
  # CI, right after scripts/test.sh, whose cargo test and build made both binaries from this tree.
  say "EDDY_SLURM_PREBUILT=1: using $bin/eddy-sim and $bin/eddy-train as built"
  [ -x "$bin/eddy-sim" ] && [ -x "$bin/eddy-train" ] || fail "$bin/eddy-sim or $bin/eddy-train is missing"
else
  say "cargo build --release -p eddy-sim-cli; -p eddy-trainer"
  cargo build --release -q -p eddy-sim-cli
  cargo build --release -q -p eddy-trainer
fi
sim="$bin/eddy-sim"
train="$bin/eddy-train"
t_build=$(secs "$t1"); t1=$(now)

# ---- the cluster ----------------------------------------------------------------------
root=$(mktemp -d /tmp/eddy-slurm.XXXXXX)
chmod 0755 "$root"
mkdir -p "$root"/{etc,state,spool,log,munge,work}
chmod 0700 "$root/munge"
pids=()
cleanup() {
  set +e
  if [ -n "${SLURM_CONF:-}" ] && [ -e "$SLURM_CONF" ]; then
    # Our cluster's jobs only (SLURM_CONF is ours); wait for their steps to end before slurmd stops.
    scancel --quiet --full $(squeue -h -o %A 2>/dev/null) 2>/dev/null
    for _ in $(seq 100); do [ -z "$(squeue -h 2>/dev/null)" ] && break; sleep 0.2; done
  fi
  for ((k = ${#pids[@]} - 1; k >= 0; k--)); do kill "${pids[k]}" 2>/dev/null; done
  for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null; done
  if [ "${EDDY_SLURM_KEEP:-0}" = "1" ]; then say "kept $root"; else rm -rf "$root"; fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
ctl_port=$(free_port)
node_port=$(free_port)
host=$(hostname -s)
node=eddynode
cpus=2

dd if=/dev/urandom of="$root/munge/munge.key" bs=1024 count=1 status=none
chmod 0400 "$root/munge/munge.key"
socket="$root/munge/munge.socket"
munged --foreground --force --key-file="$root/munge/munge.key" --socket="$socket" \
  --pid-file="$root/munge/munged.pid" --log-file="$root/log/munged.log" --seed-file="$root/munge/munged.seed" \
  >"$root/log/munged.out" 2>&1 &
pids+=($!)
for _ in $(seq 50); do [ -S "$socket" ] && break; sleep 0.1; done
[ -S "$socket" ] || fail "munged did not start: $(cat "$root/log/munged.out" "$root/log/munged.log" 2>/dev/null)"

cat >"$root/etc/slurm.conf" <<EOF
# A one-node test cluster of eddy's scripts/slurm-test.sh; nothing outside $root.
ClusterName=eddytest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctl_port
SlurmdPort=$node_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
StateSaveLocation=$root/state
SlurmdSpoolDir=$root/spool
SlurmctldPidFile=$root/slurmctld.pid
SlurmdPidFile=$root/slurmd.pid
SlurmctldLogFile=$root/log/slurmctld.log
SlurmdLogFile=$root/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
JobRequeue=1
MinJobAge=600
SlurmdParameters=config_overrides
NodeName=$node NodeAddr=127.0.0.1 NodeHostname=$host CPUs=$cpus RealMemory=2000 State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$root/etc/slurm.conf"
slurmctld -D -c -f "$SLURM_CONF" >"$root/log/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" -N "$node" >"$root/log/slurmd.out" 2>&1 &
pids+=($!)
for _ in $(seq 150); do
  state=$(sinfo -h -n "$node" -o %T 2>/dev/null || true)
  [ "$state" = "idle" ] && break
  sleep 0.2
done
[ "$state" = "idle" ] || fail "the node is not idle ($state): $(tail -n 20 "$root"/log/slurm*.log)"
say "one-node cluster up: $(sinfo -h -o '%P %D node %c CPUs %T')"
t_up=$(secs "$t1")

# State of an array task (scontrol keeps finished jobs for MinJobAge seconds).
task_state() { scontrol -o show job "$1" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -n 1 | cut -d= -f2; }
# Waits until every task of array job $1 (tasks 0..$2-1) has ended; fails unless all COMPLETED.
wait_array() {
  local job=$1 n=$2 deadline=$(($(date +%s) + ${3:-600})) states
  while :; do
    states="" done=1
    for ((k = 0; k < n; k++)); do
      s=$(task_state "${job}_$k")
      states+="${s:-UNKNOWN} "
      case "$s" in COMPLETED | FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY | BOOT_FAIL | DEADLINE) ;; *) done="" ;; esac
    done
    [ -z "$done" ] || break
    [ "$(date +%s)" -lt "$deadline" ] || fail "job $job did not finish: $states"
    sleep 0.5
  done
  for s in $states; do [ "$s" = COMPLETED ] || fail "job $job: tasks $states ($(tail -n 5 "$root"/work/*/slurm-"${job}"_*.out 2>/dev/null))"; done
}

cd "$root/work"

# ---- 1. a sharded evaluation ---------------------------------------------------------
eval_args=(--planner apf --planner ba --planner "iqn:$repo/weights/iqn.eddy" --planner "dqn:$repo/weights/dqn.eddy"
  --case tc1 --case tc2 --stream eddy --seed 18 --episodes 200)
say "unsharded: eddy-sim eval ${eval_args[*]}"
ts=$(now)
"$sim" eval "${eval_args[@]}" --quiet --json full.json >full.md
t_full=$(secs "$ts")
"$sim" cluster --shards 4 --json eval/out.json --slurm eval.sbatch --cpus-per-task 1 --sbatch=--time=0:20:00 \
  -- "${eval_args[@]}"
ts=$(now)
job=$(sbatch --parsable eval.sbatch)
say "submitted the 4-task evaluation array: job $job"
wait_array "$job" 4
t_array=$(secs "$ts")
say "all 4 tasks COMPLETED in $t_array s (unsharded run outside Slurm: $t_full s)"
"$sim" merge eval/out.json eval/out.parts/part-*.json --expect full.json >merged.md
diff <(sed -n '/^### Table II/,/^### Table III/p' full.md | grep -v '^### Table III') \
  <(sed -n '/^### Table II/,/^### Table III/p' merged.md | grep -v '^### Table III') >/dev/null \
  || fail "Table II of the merged run differs from the unsharded run's"
say "merged == unsharded (JSON bit for bit but wall-clock times; Table II identical)"

# ---- 2. a training sweep with a killed and requeued task -------------------------------
run_args=(--steps 12000 --curriculum tiny --eval-tiny 5 --eval-every 1000 --checkpoint-every 1000
  --learning-starts 500 --buffer-size 20000 --target-update 2000)
say "reference: 2 uninterrupted runs outside Slurm (seeds 0, 1)"
ts=$(now)
refs=()
for seed in 0 1; do
  "$train" train --quiet --algo iqn --seed "$seed" --out "ref/seed_$seed" "${run_args[@]}" &
  refs+=($!)
done
for pid in "${refs[@]}"; do wait "$pid" || fail "a reference run failed"; done
t_ref=$(secs "$ts")
"$train" sweep --algo iqn --seeds 0..2 --out sweep --slurm sweep.sbatch --cpus-per-task 1 -- "${run_args[@]}"
ts=$(now)
job=$(sbatch --parsable sweep.sbatch)
say "submitted the 2-task training array: job $job"
victim="${job}_1"
deadline=$(($(date +%s) + 300))
until [ -e sweep/seed_1/checkpoint.prev.bin ]; do
  [ "$(date +%s)" -lt "$deadline" ] || fail "task 1 wrote no second checkpoint"
  sleep 0.1
done
[ "$(task_state "$victim")" = RUNNING ] || fail "task 1 is $(task_state "$victim"), not running, at its second checkpoint"
scancel "$victim"
for _ in $(seq 300); do [ "$(task_state "$victim")" = CANCELLED ] && break; sleep 0.1; done
[ "$(task_state "$victim")" = CANCELLED ] || fail "scancel: task 1 is $(task_state "$victim")"
say "task 1 cancelled (scancel $victim); requeued with scontrol requeue"
scontrol requeue "$victim"
# Slurm holds a requeued job for about two minutes (its begin time); a few seconds do here. Not
# none: slurmd refuses to launch a job whose credential is from the second it revoked the
# job's old one in (the task then fails), as one run here showed with StartTime=now.
scontrol update JobId="$victim" StartTime=now+3
wait_array "$job" 2
t_sweep=$(secs "$ts")
log="sweep/slurm-${job}_1.out"
grep -q "holds a run: resuming it" "$log" || fail "task 1 did not resume: $(cat "$log")"
resumed=$(grep -o 'resuming .* at step [0-9]* of [0-9]*' "$log" | tail -n 1)
step=$(echo "$resumed" | awk '{print $(NF-2)}')
[ -n "$step" ] && [ "$step" -gt 0 ] && [ "$step" -lt 12000 ] || fail "task 1 was not interrupted mid-run: $resumed"
say "task 1 (restart $(grep -o 'restart [0-9]*' "$log" | tail -n 1 | cut -d' ' -f2)): $resumed"
strip_wall() { python3 -c 'import json, sys
for line in open(sys.argv[1]):
    r = json.loads(line); r.pop("wall_seconds", None); r.pop("eval_seconds", None); print(json.dumps(r, sort_keys=True))' "$1"; }
for seed in 0 1; do
  "$train" export --checkpoint "ref/seed_$seed" --out "ref/seed_$seed.eddy" >/dev/null
  "$train" export --checkpoint "sweep/seed_$seed" --out "sweep/seed_$seed.eddy" >/dev/null
  a=$(sha256sum <"ref/seed_$seed.eddy" | cut -d' ' -f1)
  b=$(sha256sum <"sweep/seed_$seed.eddy" | cut -d' ' -f1)
  [ "$a" = "$b" ] || fail "seed $seed: weights $b under Slurm, $a uninterrupted"
  cmp -s <(strip_wall "ref/seed_$seed/eval.jsonl") <(strip_wall "sweep/seed_$seed/eval.jsonl") \
    || fail "seed $seed: evaluation log differs from the uninterrupted run's"
  say "seed $seed: weights sha256 $b = uninterrupted; evaluation log ($(wc -l <"sweep/seed_$seed/eval.jsonl") lines) equal"
done
say "passed"
echo "slurm-test: install ${t_install} s, build ${t_build} s, cluster up ${t_up} s;" \
  "evaluation, 4 shards of 400 scenarios x 4 planners: ${t_array} s (unsharded, outside Slurm: ${t_full} s);" \
  "training, 2 runs of 12,000 steps, one killed and requeued: ${t_sweep} s (the uninterrupted pair: ${t_ref} s);" \
  "total $(secs "$t0") s"
