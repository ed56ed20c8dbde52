#!/usr/bin/env bash
# A one-node Slurm cluster on localhost, run as the caller's own processes (for tests, and to try
# `mabdi-bench slurm` without a cluster): munged with its own socket and key, slurmctld and slurmd
# with a slurm.conf in DIR (proctrack/linuxproc, task/none, no accounting, two free ports, state and
# spool folders under DIR). Needs Debian's slurm-wlm and munge (tools/bootstrap.sh installs them).
#   tools/local_slurm.sh start DIR   starts it and prints the line to use it: export SLURM_CONF=DIR/slurm.conf
#   tools/local_slurm.sh stop DIR    stops the daemons that start started, by their pids (DIR/pids)
set -euo pipefail
cmd=${1:-}
D=${2:-}
[ -n "$cmd" ] && [ -n "$D" ] || { echo "usage: $0 start|stop DIR" >&2; exit 2; }

if [ "$cmd" = stop ]; then
  [ -f "$D/pids" ] || exit 0
  pids=$(cat "$D/pids")
  for p in $pids; do kill "$p" 2>/dev/null || true; done
  for p in $pids; do
    for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$p" 2>/dev/null || true
  done
  rm -f "$D/pids"
  exit 0
fi
[ "$cmd" = start ] || { echo "usage: $0 start|stop DIR" >&2; exit 2; }
for c in munged slurmctld slurmd sinfo; do
  command -v "$c" >/dev/null || { echo "$0: $c is not installed (tools/bootstrap.sh installs slurm-wlm and munge)" >&2; exit 1; }
done
mkdir -p "$D/munge" "$D/ctld" "$D/spool" "$D/log"
D=$(cd "$D" && pwd)
: > "$D/pids"
chmod 700 "$D/munge"
[ -f "$D/munge/munge.key" ] || { head -c 1024 /dev/urandom > "$D/munge/munge.key"; chmod 400 "$D/munge/munge.key"; }
SOCK="$D/munge/munge.socket"
munged -F -f -S "$SOCK" --key-file="$D/munge/munge.key" --pid-file="$D/munge/munged.pid" \
  --log-file="$D/munge/munged.log" --seed-file="$D/munge/munged.seed" > "$D/log/munged.out" 2>&1 &
echo $! >> "$D/pids"
for _ in $(seq 100); do [ -S "$SOCK" ] && break; sleep 0.1; done
[ -S "$SOCK" ] || { echo "$0: munged did not create its socket $SOCK: $(tail -n 5 "$D/log/munged.out")" >&2; exit 1; }
read -r PCTLD PD < <(/usr/bin/python3 -c '
import socket
s = [socket.socket() for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*[x.getsockname()[1] for x in s])')
NODE=$(hostname -s)
USER_NAME=$(id -un)
cat > "$D/slurm.conf" <<CONF
ClusterName=mabdilocal
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=$PCTLD
SlurmdPort=$PD
SlurmUser=$USER_NAME
SlurmdUser=$USER_NAME
AuthType=auth/munge
AuthInfo=socket=$SOCK
CredType=cred/munge
StateSaveLocation=$D/ctld
SlurmdSpoolDir=$D/spool
SlurmctldPidFile=$D/slurmctld.pid
SlurmdPidFile=$D/slurmd.pid
SlurmctldLogFile=$D/log/slurmctld.log
SlurmdLogFile=$D/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
MinJobAge=600
KillWait=5
InactiveLimit=0
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=local Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$D/slurm.conf"
slurmctld -D -f "$SLURM_CONF" > "$D/log/slurmctld.out" 2>&1 &
echo $! >> "$D/pids"
slurmd -D -f "$SLURM_CONF" -N "$NODE" > "$D/log/slurmd.out" 2>&1 &
echo $! >> "$D/pids"
for _ in $(seq 600); do
  if sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
    echo "export SLURM_CONF=$SLURM_CONF  # node $NODE, slurmctld port $PCTLD, slurmd port $PD"
    exit 0
  fi
  sleep 0.2
done
echo "$0: the node did not come up: $(sinfo 2>&1 | tail -n 3); logs in $D/log" >&2
"$0" stop "$D"
exit 1
