#!/usr/bin/env bash
# Tests `opac sweep --slurm` against a real Slurm: a one-node cluster on this machine.
#
#   scripts/slurm-test.sh            (as root; installs what is missing)
#
# 1. Installs Debian's `slurm-wlm` and `munge` with apt where they are missing.
# 2. Starts, under a temporary folder and with nothing of the system's configuration,
#    `munged` (its own key and socket), `slurmctld` and `slurmd` for one node on
#    localhost: no cgroups (proctrack/linuxproc, task/none), no accounting.
# 3. Submits a tiny sweep with `opac sweep --slurm` (two algorithms, two seeds, a few
#    hundred steps of InvertedPendulum-v5), requeues one array task while its run is
#    going (as a preemption would), waits by polling the run folders, and checks every
#    run folder: finished, every evaluation present once, and the requeued task resumed.
# 4. Stops what it started (trap) and removes the temporary folder.
#
# Where Slurm cannot be installed or started it prints "SKIP: <what is missing>",
# appends the same to the file named by OPAC_SKIP_LOG (make test's skip line), and
# exits 0. Any other failure exits non-zero with the daemons' logs.
# Environment: OPAC (the binary; default target/debug/opac, built if missing),
# SLURM_TEST_TIMEOUT (seconds to wait for the sweep, default 300), KEEP=1 keeps the
# temporary folder.
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
timeout=${SLURM_TEST_TIMEOUT:-300}

skip() {
    echo "SKIP: $*"
    # make test's last line names every skip (scripts/skip-line.sh).
    if [ -n "${OPAC_SKIP_LOG:-}" ]; then
        echo "real-Slurm sweep test (scripts/slurm-test.sh): $*" >> "$OPAC_SKIP_LOG"
    fi
    exit 0
}
fail() {
    echo "FAIL: $*" >&2
    for log in "${tmp:-/nonexistent}"/*.log; do
        [ -f "$log" ] || continue
        echo "---- $log (last 30 lines)" >&2
        tail -n 30 "$log" >&2
    done
    for log in "${out:-/nonexistent}"/logs/slurm-*.out; do
        [ -f "$log" ] || continue
        echo "---- $log" >&2
        tail -n 30 "$log" >&2
    done
    exit 1
}

# ---- 1. Slurm and munge ---------------------------------------------------------------
need_install=()
for pair in munged:munge slurmctld:slurm-wlm slurmd:slurm-wlm sbatch:slurm-wlm; do
    command -v "${pair%%:*}" >/dev/null 2>&1 || need_install+=("${pair#*:}")
done
if [ ${#need_install[@]} -gt 0 ]; then
    packages=$(printf '%s\n' "${need_install[@]}" | sort -u | xargs)
    [ "$(id -u)" = 0 ] || skip "Slurm is not installed (missing: $packages) and installing it needs root"
    command -v apt-get >/dev/null 2>&1 || skip "Slurm is not installed (missing: $packages) and there is no apt-get"
    echo "slurm-test: installing $packages with apt-get"
    # Keep the packages from starting system services with the system configuration.
    made_policy=""
    if [ ! -e /usr/sbin/policy-rc.d ]; then
        printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
        chmod +x /usr/sbin/policy-rc.d
        made_policy=1
    fi
    installed=1
    if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $packages \
        >/tmp/slurm-test-apt.log 2>&1; then
        DEBIAN_FRONTEND=noninteractive apt-get update -q >>/tmp/slurm-test-apt.log 2>&1 || true
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $packages \
            >>/tmp/slurm-test-apt.log 2>&1 || installed=""
    fi
    [ -n "$made_policy" ] && rm -f /usr/sbin/policy-rc.d
    [ -n "$installed" ] || skip "apt-get could not install $packages (see /tmp/slurm-test-apt.log)"
fi
for cmd in munged slurmctld slurmd sbatch scontrol; do
    command -v "$cmd" >/dev/null 2>&1 || skip "$cmd is not on PATH ($PATH), even after installing"
done
[ "$(id -u)" = 0 ] || skip "a private slurmd must run as root to start jobs; run this script as root"

# ---- the opac binary ------------------------------------------------------------------
if [ -z "${OPAC:-}" ]; then
    OPAC=$root/target/debug/opac
    [ -x "$OPAC" ] || (cd "$root" && cargo build --quiet)
fi
[ -x "$OPAC" ] || fail "no opac binary at $OPAC"

# ---- 2. A private one-node cluster ----------------------------------------------------
tmp=$(mktemp -d /tmp/opac-slurm-test.XXXXXX)
chmod 0755 "$tmp"
pids=()
cleanup() {
    local status=$?
    if [ -n "${job:-}" ]; then scancel "$job" >/dev/null 2>&1 || true; fi
    for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
    for pid in "${pids[@]}"; do
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$pid" 2>/dev/null || true
    done
    if [ -z "${KEEP:-}" ]; then rm -rf "$tmp"; else echo "slurm-test: kept $tmp"; fi
    exit $status
}
trap cleanup EXIT
trap 'exit 130' INT TERM

mkdir -p "$tmp/munge" "$tmp/state" "$tmp/spool"
chmod 0700 "$tmp/munge"
dd if=/dev/urandom of="$tmp/munge/munge.key" bs=1024 count=1 status=none
chmod 0400 "$tmp/munge/munge.key"
socket=$tmp/munge/munge.socket
munged --foreground --force --key-file="$tmp/munge/munge.key" --socket="$socket" \
    --pid-file="$tmp/munge/munged.pid" --seed-file="$tmp/munge/munged.seed" \
    --log-file="$tmp/munged.log" >/dev/null 2>&1 &
pids+=($!)
for _ in $(seq 50); do [ -S "$socket" ] && break; sleep 0.1; done
[ -S "$socket" ] || skip "munged did not start (see its log: $(tail -n 3 "$tmp/munged.log" 2>/dev/null | tr '\n' ' '))"
if command -v munge >/dev/null && command -v unmunge >/dev/null; then
    munge -S "$socket" -n | unmunge -S "$socket" >/dev/null 2>&1 ||
        fail "munge cannot decode its own credential"
fi

host=$(hostname -s)
# The node as slurmd sees it (CPUs, sockets, memory), so that it is not drained.
node=$(slurmd -C 2>/dev/null | grep '^NodeName=' | sed 's/ UpTime=.*//') ||
    skip "slurmd -C cannot describe this machine"
[ -n "$node" ] || skip "slurmd -C printed no node line"
# Ports from the process id, so that two test runs on one machine do not collide.
ctld_port=$((20000 + $$ % 20000))
slurmd_port=$((ctld_port + 1))
export SLURM_CONF=$tmp/slurm.conf
cat >"$SLURM_CONF" <<EOF
ClusterName=opactest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/slurmctld.log
SlurmdLogFile=$tmp/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SwitchType=switch/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
MinJobAge=300
KillWait=5
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -D -i -f "$SLURM_CONF" >"$tmp/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >"$tmp/slurmd.out" 2>&1 &
pids+=($!)
up=""
for _ in $(seq 100); do
    if scontrol show node "$host" 2>/dev/null | grep -Eq 'State=(IDLE|MIXED|ALLOCATED)'; then
        up=1
        break
    fi
    sleep 0.2
done
if [ -z "$up" ]; then
    for pid in "${pids[@]}"; do
        kill -0 "$pid" 2>/dev/null || skip "a Slurm daemon exited at start: $(tail -n 3 "$tmp"/slurm*.log "$tmp"/slurm*.out 2>/dev/null | tr '\n' ' ')"
    done
    fail "the node did not become idle: $(scontrol show node "$host" 2>&1 | grep -Eo 'State=[^ ]+|Reason=.*')"
fi
echo "slurm-test: one-node cluster up ($node)"

# ---- 3. The sweep ---------------------------------------------------------------------
out=$tmp/sweep
algos=opac,sac
seeds=0..2
steps=3000
task=InvertedPendulum-v5
train=(--eval-every 500 --eval-episodes 2 --random-steps 200 --batch-size 32
    --hidden 32,32 --checkpoint-every 250 --quiet)
sweep=("$OPAC" sweep --algos "$algos" --envs "$task" --seeds "$seeds" --steps "$steps"
    --out "$out" --slurm --cpus-per-task 1 --time 00:10:00 --job-name opac-slurm-test)
"${sweep[@]}" --dry-run -- "${train[@]}" >"$tmp/dry-run.sbatch" || fail "opac sweep --slurm --dry-run failed"
grep -q '^#SBATCH --array=0-3$' "$tmp/dry-run.sbatch" || fail "the dry run does not ask for array 0-3: $(cat "$tmp/dry-run.sbatch")"
[ ! -e "$out" ] || fail "--dry-run wrote $out"
job=$("${sweep[@]}" -- "${train[@]}") || fail "opac sweep --slurm failed"
[[ "$job" =~ ^[0-9]+$ ]] || fail "opac sweep --slurm printed '$job', not a job id"
echo "slurm-test: submitted job $job"
# While the job is queued or running, the same runs may not be submitted again.
if second=$("${sweep[@]}" -- "${train[@]}" 2>&1); then
    fail "a second submission while job $job runs was accepted: $second"
fi
echo "$second" | grep -q "job(s) $job of this sweep are still queued or running" ||
    fail "a second submission was refused for another reason: $second"

runs=()
for a in ${algos//,/ }; do
    for s in 0 1; do runs+=("$out/$a/$task/seed-$s"); done
done
state_of() { sed -n 's/.*"state": *"\([a-z]*\)".*/\1/p' "$1/status.json" 2>/dev/null || true; }
checkpoint_of() { sed -n 's/.*"step": *\([0-9]*\).*/\1/p' "$1/checkpoint/meta.json" 2>/dev/null || true; }

# Requeue array task 0 once its run has a checkpoint and is still going, as a
# preemption would; the task must resume the run when it starts again.
requeued=""
deadline=$((SECONDS + timeout))
while [ $SECONDS -lt $deadline ]; do
    step=$(checkpoint_of "${runs[0]}")
    if [ -n "$step" ] && [ "$(state_of "${runs[0]}")" = running ]; then
        if scontrol requeue "${job}_0" 2>"$tmp/requeue.err"; then
            requeued=$step
            echo "slurm-test: requeued task ${job}_0 at checkpoint step $step"
        else
            echo "slurm-test: could not requeue: $(cat "$tmp/requeue.err")"
        fi
        break
    fi
    [ "$(state_of "${runs[0]}")" = finished ] && break
    sleep 0.05
done
[ -n "$requeued" ] || echo "slurm-test: note: run 0 finished before it could be requeued; the requeue is not tested"

# Slurm sets a requeued job's begin time two minutes ahead; bring it forward.
finished=""
while [ $SECONDS -lt $deadline ]; do
    done_runs=0
    for r in "${runs[@]}"; do [ "$(state_of "$r")" = finished ] && done_runs=$((done_runs + 1)); done
    if [ $done_runs -eq ${#runs[@]} ]; then finished=1; break; fi
    if scontrol show job "$job" 2>/dev/null | grep -q 'JobState=FAILED'; then
        fail "an array task failed: $(scontrol show job "$job" | grep -E 'JobId=|JobState=' | tr '\n' ' ')"
    fi
    if [ -n "$requeued" ]; then
        scontrol update JobId="${job}_0" StartTime=now >/dev/null 2>&1 || true
    fi
    sleep 1
done
[ -n "$finished" ] || fail "the sweep did not finish in ${timeout}s: $(scontrol show job "$job" 2>&1 | grep -E 'JobState|Reason' | tr '\n' ' ')"

# ---- checks ---------------------------------------------------------------------------
want=$(seq 500 500 "$steps" | tr '\n' ' ')
for r in "${runs[@]}"; do
    for f in config.json eval.csv train.csv status.json checkpoint/meta.json; do
        [ -e "$r/$f" ] || fail "$r has no $f"
    done
    got=$(tail -n +2 "$r/eval.csv" | cut -d, -f1 | tr '\n' ' ')
    [ "$got" = "$want" ] || fail "$r/eval.csv has steps '$got', expected '$want'"
    grep -q "\"steps\": $steps" "$r/config.json" || fail "$r/config.json does not say $steps steps"
done
grep -q '"algo": "sac"' "$out/sac/$task/seed-1/config.json" || fail "the sac run is not sac"
logs=$(ls "$out"/logs/slurm-"${job}"_*.out 2>/dev/null | wc -l)
[ "$logs" -eq 4 ] || fail "expected 4 array-task logs, found $logs"
if [ -n "$requeued" ]; then
    log=$out/logs/slurm-${job}_0.out
    grep -q 'resume (from step' "$log" || fail "the requeued task did not resume its run: $(cat "$log")"
    grep -q 'restart 1' "$log" || fail "the log does not show the task's restart: $(cat "$log")"
fi
# Every run is finished: submitting again submits nothing.
again=$("${sweep[@]}" -- "${train[@]}" 2>&1) || fail "re-submitting failed: $again"
echo "$again" | grep -q 'nothing to submit' || fail "re-submitting a finished sweep did not say so: $again"
# A local sweep of the finished folder asks squeue, finds the job gone, skips every run.
local_run=$("${sweep[@]:0:12}" --jobs 2 -- "${train[@]}" 2>&1) || fail "the local re-run failed: $local_run"
[ "$(echo "$local_run" | grep -c 'skip (finished at step')" -eq 4 ] ||
    fail "the local re-run did not skip all four runs: $local_run"
"$OPAC" report "$out" --out "$tmp/report" --bootstrap-reps 200 >/dev/null 2>&1 || fail "opac report failed"
grep -q '(n=2)' "$tmp/report/max-return.md" || fail "the report table lacks two seeds per algorithm"

echo "PASS: Slurm job $job ran ${#runs[@]} runs of opac sweep --slurm to the end${requeued:+ (task 0 requeued at step $requeued and resumed)}"
