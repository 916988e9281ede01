#!/usr/bin/env bash
# A single-node Slurm on this machine, for trying launch/slurm-sweep.sh (and for
# the Slurm test): munge plus slurmctld and slurmd, configured for this host's
# cores, with state under a scratch folder. Needs root and Debian's slurm-wlm and
# munge packages (`apt-get install slurm-wlm munge`).
#
#   sudo launch/slurm-local.sh start    # prints the partition once it is up
#   sudo launch/slurm-local.sh stop
set -euo pipefail
cmd=${1:-}
state=${SLURM_LOCAL_DIR:-/tmp/slurm-local}
conf=/etc/slurm/slurm.conf
case "$cmd" in
  start)
    for b in munged slurmctld slurmd sinfo sbatch; do
      command -v "$b" >/dev/null || { echo "slurm-local: $b is missing (apt-get install slurm-wlm munge)" >&2; exit 3; }
    done
    [[ $(id -u) -eq 0 ]] || { echo "slurm-local: run as root" >&2; exit 3; }
    host=$(hostname -s)
    cpus=$(nproc)
    mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 / 2 ))
    mkdir -p "$state"/{ctld,d,log} /run/munge /etc/slurm
    if [[ ! -s /etc/munge/munge.key ]]; then
      dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null
    fi
    chown munge:munge /etc/munge/munge.key /run/munge 2>/dev/null || true
    chmod 400 /etc/munge/munge.key
    pgrep -x munged >/dev/null || runuser -u munge -- munged
    cat >"$conf" <<CONF
ClusterName=local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
StateSaveLocation=$state/ctld
SlurmdSpoolDir=$state/d
SlurmctldPidFile=$state/slurmctld.pid
SlurmdPidFile=$state/slurmd.pid
SlurmctldLogFile=$state/log/slurmctld.log
SlurmdLogFile=$state/log/slurmd.log
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
    pgrep -x slurmctld >/dev/null || slurmctld
    pgrep -x slurmd >/dev/null || slurmd
    for _ in $(seq 1 60); do
      if sinfo -h -o '%t' 2>/dev/null | grep -qE '^(idle|mix|alloc)'; then
        sinfo
        exit 0
      fi
      scontrol update nodename="$host" state=resume >/dev/null 2>&1 || true
      sleep 1
    done
    echo "slurm-local: the node did not come up; see $state/log/" >&2
    sinfo >&2 || true
    exit 1
    ;;
  stop)
    pkill -x slurmd || true
    pkill -x slurmctld || true
    pkill -x munged || true
    ;;
  *)
    sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
    ;;
esac
