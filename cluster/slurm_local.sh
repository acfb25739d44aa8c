#!/usr/bin/env bash
# Starts (or stops) a single-node Slurm cluster on localhost from Debian's slurm-wlm + munge packages,
# for rdvo's cluster test and for trying the sbatch files by hand.
#   bash cluster/slurm_local.sh start STATE_DIR   # writes STATE_DIR/slurm.conf, starts munged, slurmctld, slurmd
#   bash cluster/slurm_local.sh stop STATE_DIR
# After `start`, export SLURM_CONF=STATE_DIR/slurm.conf (the script prints it) and use sbatch/squeue.
# No cgroups are needed: proctrack/linuxproc and task/none.
set -euo pipefail
cmd=${1:?usage: slurm_local.sh start|stop STATE_DIR}
state=$(mkdir -p "${2:?usage: slurm_local.sh start|stop STATE_DIR}" && cd "$2" && pwd)
conf=$state/slurm.conf

stop() {
  for f in slurmd slurmctld munged; do
    if [ -f "$state/$f.pid" ]; then kill "$(cat "$state/$f.pid")" 2>/dev/null || true; fi
  done
  sleep 1
  for f in slurmd slurmctld munged; do
    if [ -f "$state/$f.pid" ]; then kill -9 "$(cat "$state/$f.pid")" 2>/dev/null || true; rm -f "$state/$f.pid"; fi
  done
}

if [ "$cmd" = stop ]; then stop; exit 0; fi
[ "$cmd" = start ] || { echo "slurm_local.sh: unknown command '$cmd' (start|stop)" >&2; exit 2; }
for b in munged slurmctld slurmd sbatch; do
  command -v "$b" >/dev/null || { echo "slurm_local.sh: $b not found (apt-get install slurm-wlm munge)" >&2; exit 2; }
done

host=$(hostname -s)
cpus=$(nproc)
mem_mb=$(( $(awk '/MemTotal/{print $2}' /proc/meminfo) / 1024 - 1024 ))
user=$(id -un)
mkdir -p "$state/spool/ctld" "$state/spool/d" "$state/munge" "$state/log"
chmod 700 "$state/munge"

# munge: a private key and socket so we never touch the system's munge instance.
[ -f "$state/munge/munge.key" ] || { dd if=/dev/urandom of="$state/munge/munge.key" bs=1024 count=1 status=none; chmod 400 "$state/munge/munge.key"; }
munged --key-file="$state/munge/munge.key" --socket="$state/munge/munge.socket" \
  --pid-file="$state/munged.pid" --log-file="$state/log/munged.log" --seed-file="$state/munge/seed" -f
sleep 0.5

port_base=$(( 20000 + (RANDOM % 20000) ))
cat > "$conf" <<CONF
ClusterName=rdvo-local
SlurmctldHost=$host
SlurmUser=$user
SlurmdUser=root
SlurmctldPort=$port_base
SlurmdPort=$((port_base + 1))
AuthType=auth/munge
AuthInfo=socket=$state/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$state/spool/ctld
SlurmdSpoolDir=$state/spool/d
SlurmctldPidFile=$state/slurmctld.pid
SlurmdPidFile=$state/slurmd.pid
SlurmctldLogFile=$state/log/slurmctld.log
SlurmdLogFile=$state/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=30
MinJobAge=300
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
export SLURM_CONF=$conf
slurmctld -f "$conf" -L "$state/log/slurmctld.log"
slurmd -f "$conf" -L "$state/log/slurmd.log"
for _ in $(seq 1 30); do
  if sinfo -h -o '%T' 2>/dev/null | grep -qE 'idle|mixed|alloc'; then
    echo "SLURM_CONF=$conf"; exit 0
  fi
  sleep 1
done
echo "slurm_local.sh: the node did not become idle; logs in $state/log" >&2
sinfo >&2 || true
tail -20 "$state/log/slurmctld.log" "$state/log/slurmd.log" >&2 || true
exit 1
