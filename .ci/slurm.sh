#!/usr/bin/env bash
# A sweep as a Slurm job array on a real one-node Slurm (issue 19): installs Debian's slurm-wlm
# and munge, starts munged, slurmctld and slurmd for this host on localhost, emits the sbatch
# script of a small Maze sweep (2 methods x 2 seeds x 300 episodes) with `gene sweep --emit
# slurm`, submits it as a 4-task array, waits, summarises with `gene sweep --summarise`, and
# checks that summary.csv (and every run's curve.csv) equals the same sweep run locally with
# `--jobs 2`, byte for byte. The daemons it started are stopped at the end, pass or fail.
#
# The minimal slurm.conf (below) that works as root in a container without systemd or
# cgroups, found on Debian 12's Slurm 22.05: SlurmUser=root and SlurmdUser=root,
# ProctrackType=proctrack/linuxproc, TaskPlugin=task/none, JobAcctGatherType and
# AccountingStorageType none, SelectType=select/cons_tres with CR_CPU, ReturnToService=2,
# the node named by `hostname -s` at 127.0.0.1 with `nproc` CPUs, and state, spool, pid and
# log files under $WORK. slurmd logs "can not load PMIx library" errors; they are harmless
# (MpiDefault=none).
#
#   GENE=path/to/gene   the binary (default: built here in the dev profile, whose dependencies
#                       `cargo test` has built already; a release build would rebuild them all)
#   WORK=dir            scratch (default: a fresh mktemp -d, removed on success)
set -euo pipefail
cd "$(dirname "$0")/.."

t0=$(date +%s)
step() { printf '\n== %s (at %s s) ==\n' "$*" "$(($(date +%s) - t0))"; }

step "slurm: install slurm-wlm and munge"
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null ||
    ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    apt-get update
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends slurm-wlm munge
fi
started=$(date +%s)

if [ -z "${GENE:-}" ]; then
    step "slurm: build gene"
    cargo build -q -p gene-host --bin gene
    GENE=$PWD/target/debug/gene
fi
GENE=$(realpath "$GENE")
WORK=${WORK:-$(mktemp -d /tmp/gene-slurm.XXXXXX)}
mkdir -p "$WORK"/{state,spool,log,run}
WORK=$(realpath "$WORK")
export SLURM_CONF=$WORK/slurm.conf
sweep=(--env maze --methods gene,none --seeds 2 --p 0.8 --max-episodes 300)

# The daemons this script started, by pid; stopped on every exit.
pids=()
stop() {
    local rc=$?
    for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
    for pid in "${pids[@]}"; do
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$pid" 2>/dev/null || true
    done
    if [ "$rc" -ne 0 ]; then
        echo "slurm step failed (rc $rc); logs:" >&2
        tail -n 30 "$WORK"/log/*.log "$WORK"/slurm/out/* 2>/dev/null >&2 || true
    fi
    exit "$rc"
}
trap stop EXIT

step "slurm: the same sweep locally (--jobs 2)"
"$GENE" sweep "${sweep[@]}" --jobs 2 --out "$WORK/local" --quiet >"$WORK/local.log"

step "slurm: start munged, slurmctld, slurmd"
node=$(hostname -s)
cat >"$SLURM_CONF" <<EOF
ClusterName=gene-ci
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/run/slurmctld.pid
SlurmdPidFile=$WORK/run/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MpiDefault=none
SwitchType=switch/none
NodeName=$node NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    [ -s /etc/munge/munge.key ] || { mungekey --create 2>/dev/null || create-munge-key; }
    mkdir -p /run/munge && chown munge:munge /run/munge
    runuser -u munge -- /usr/sbin/munged
    for _ in $(seq 50); do [ -s /run/munge/munged.pid ] && break; sleep 0.1; done
    pids+=("$(cat /run/munge/munged.pid)")
    munge -n | unmunge >/dev/null
fi
slurmctld -f "$SLURM_CONF"
for _ in $(seq 100); do [ -s "$WORK/run/slurmctld.pid" ] && break; sleep 0.1; done
pids+=("$(cat "$WORK/run/slurmctld.pid")")
slurmd -f "$SLURM_CONF"
for _ in $(seq 100); do [ -s "$WORK/run/slurmd.pid" ] && break; sleep 0.1; done
pids+=("$(cat "$WORK/run/slurmd.pid")")
for _ in $(seq 60); do
    sinfo -h -N -o '%T' 2>/dev/null | grep -qx idle && break
    sleep 1
done
sinfo -N

step "slurm: a 4-task array of the sweep"
"$GENE" sweep "${sweep[@]}" --out "$WORK/slurm" --emit slurm --tasks 4 --cpus-per-task 1 \
    --time 10:00 --slurm-output "$WORK/slurm/out/%A_%a.out"
cat "$WORK/slurm/sweep.sbatch"
timeout 600 sbatch --wait "$WORK/slurm/sweep.sbatch"
for log in "$WORK"/slurm/out/*.out; do echo "-- $log"; cat "$log"; done
# Every run was trained by exactly one task.
ran=$(cat "$WORK"/slurm/out/*.out | grep -cE ': ran( again)? \(' || true)
runs=$(find "$WORK/local" -mindepth 1 -maxdepth 1 -type d | wc -l)
if [ "$ran" -ne "$runs" ] || [ "$(cat "$WORK"/slurm/out/*.out | grep -E ': ran( again)? \(' | sed 's/:.*//' | sort | uniq -d)" ]; then
    echo "expected each of $runs runs to be run once by the array, got $ran 'ran' lines" >&2
    exit 1
fi

step "slurm: summarise and compare with the local sweep"
"$GENE" sweep --summarise "$WORK/slurm" >"$WORK/summarise.log"
cmp "$WORK/local/summary.csv" "$WORK/slurm/summary.csv"
for run in "$WORK"/local/*/; do
    cmp "$run/curve.csv" "$WORK/slurm/$(basename "$run")/curve.csv"
done
cat "$WORK/slurm/summary.csv"
echo "slurm: summary.csv and $runs curves equal byte for byte ($(($(date +%s) - started)) s after the install)"
rm -rf "$WORK"
