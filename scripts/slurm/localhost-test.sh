#!/usr/bin/env bash
# Proves the Slurm path for real: a one-node Slurm on localhost (Debian's
# slurm-wlm and munge, daemons started by hand, no systemd) runs a sweep as a
# job array of shards; `ecocam merge` assembles them and the result must equal
# the unsharded run, point for point (timings aside).
# Usage: scripts/slurm/localhost-test.sh [path/to/ecocam]   (run as root)
set -euo pipefail
cd "$(dirname "$0")/../.."
ECOCAM=$(readlink -f "${1:-target/release/ecocam}")
W=$(mktemp -d /tmp/ecocam-slurm.XXXXXX)
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq && apt-get install -y -qq slurm-wlm munge >/dev/null
fi
cleanup() {
  # The daemons of this run only (they name our config); then the folder,
  # kept on failure for its logs.
  pkill -f "$W/slurm.conf" 2>/dev/null || true
  for _ in $(seq 20); do pgrep -f "$W/slurm.conf" >/dev/null || break; sleep 0.5; done
  pkill -9 -f "$W/slurm.conf" 2>/dev/null || true
  # munged writes its seed file as it stops: wait for it before removing
  # the folder (an rm racing it failed a CI run: "munge: Directory not empty").
  if [ -n "${MUNGE_PID:-}" ]; then
    kill "$MUNGE_PID" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$MUNGE_PID" 2>/dev/null || break; sleep 0.1; done
  fi
  if [ "${OK:-0}" = 1 ]; then rm -rf "$W" || true; else echo "slurm test failed: logs in $W" >&2; fi
}
trap cleanup EXIT
# munge: a key of our own, its own socket.
mkdir -p "$W/munge" && chmod 700 "$W/munge"
dd if=/dev/urandom of="$W/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$W/munge/munge.key"
munged --force --key-file="$W/munge/munge.key" --socket="$W/munge/munge.socket" \
  --pid-file="$W/munge/munged.pid" --log-file="$W/munge/munged.log" --seed-file="$W/munge/munge.seed"
MUNGE_PID=$(cat "$W/munge/munged.pid")
HOST=$(hostname -s)
CPUS=$(nproc)
mkdir -p "$W/state" "$W/spool"
cat >"$W/slurm.conf" <<CONF
ClusterName=ecocam
SlurmctldHost=$HOST(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$W/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$W/state
SlurmdSpoolDir=$W/spool
SlurmctldPidFile=$W/slurmctld.pid
SlurmdPidFile=$W/slurmd.pid
SlurmctldLogFile=$W/slurmctld.log
SlurmdLogFile=$W/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
ReturnToService=2
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
export SLURM_CONF=$W/slurm.conf
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)' && break
  sleep 1
done
sinfo
if ! sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
  echo "slurm: the node did not come up" >&2
  exit 1
fi
# A duty-cycle sweep and a design sweep (gear ratio × catalogue motor), each as
# a 2-task array; each merged result must equal its unsharded run.
for SWEEP in sweeps/tiny.toml sweeps/tiny-design.toml; do
  NAME=$(basename "$SWEEP" .toml)
  OUT=$W/sharded-$NAME
  mkdir -p "$OUT"
  SWEEP=$(readlink -f "$SWEEP") OUT=$OUT ECOCAM=$ECOCAM \
    timeout 600 sbatch --wait --array=1-2 --cpus-per-task=1 --chdir="$W" --export=ALL scripts/slurm/sweep-array.sbatch
  "$ECOCAM" merge --sweep "$SWEEP" "$OUT"
  "$ECOCAM" sweep "$SWEEP" --out "$W/whole-$NAME" --quiet
  python3 - "$OUT/results.jsonl" "$W/whole-$NAME/results.jsonl" "$NAME" <<'PY'
import json, sys
rows = [[json.loads(l) for l in open(f)] for f in sys.argv[1:3]]
for r in rows[0] + rows[1]:
    r["seconds"] = 0
assert len(rows[0]) == 4 and rows[0] == rows[1], f"{sys.argv[3]}: Slurm shards merged differ from the unsharded sweep"
print(f"slurm: {sys.argv[3]}: 2 array tasks merged equal the unsharded run (4 points)")
PY
done
[ -f "$W/sharded-tiny-design/designs.csv" ] || { echo "slurm: merge wrote no designs.csv" >&2; exit 1; }
echo "slurm: 2 passed, 0 failed"
OK=1
