#!/usr/bin/env bash
# A throwaway single-node SLURM on localhost (Debian 12 packages, no systemd, run as root) for the SLURM
# workflow test. Without an accounting database, submit with
# `--slurm-status-command squeue --slurm-no-account` (docs: cluster).
#
#   tools/slurm_local.sh install        Debian's slurmctld, slurmd, slurm-client and munge (apt)
#   tools/slurm_local.sh start DIR      start munged (unless running), slurmctld and slurmd; state in DIR
#   tools/slurm_local.sh stop DIR       stop every daemon that `start DIR` started, by its PID file
#
# The configuration must sit at the default /etc/slurm/slurm.conf: Snakemake's slurm-jobstep plugin strips
# every SLURM_* variable (SLURM_CONF too) before its inner srun. `start` writes it only where none exists
# or where it wrote it before (first line MARK below), and `stop` removes it again: a real cluster's
# configuration is never overwritten.
set -euo pipefail
CONF=/etc/slurm/slurm.conf
MARK="# vlaprobe tools/slurm_local.sh: throwaway single-node cluster"

install_packages() {
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  # The postinst scripts cannot start services without systemd: harmless, `start` runs the daemons.
  apt-get install -y -q --no-install-recommends slurmctld slurmd slurm-client munge
}

write_conf() {
  local dir=$1 host mem
  host=$(hostname -s)
  mem=$(( $(awk '/MemTotal/{print int($2/1024)}' /proc/meminfo) * 85 / 100 ))
  # MinJobAge 300 keeps finished jobs visible to squeue long enough for the executor's status checks.
  if [ -e "$CONF" ] && [ "$(head -n1 "$CONF")" != "$MARK" ]; then
    echo "slurm_local: $CONF exists and is not ours: refusing to overwrite a real cluster's configuration" >&2
    exit 4
  fi
  mkdir -p "$(dirname "$CONF")"
  cat > "$CONF" <<EOF
$MARK
ClusterName=vlaprobe-ci
SlurmctldHost=${host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MinJobAge=300
KillWait=5
SlurmctldTimeout=30
SlurmdTimeout=30
StateSaveLocation=${dir}/ctld
SlurmdSpoolDir=${dir}/d
SlurmctldPidFile=${dir}/slurmctld.pid
SlurmdPidFile=${dir}/slurmd.pid
SlurmctldLogFile=${dir}/slurmctld.log
SlurmdLogFile=${dir}/slurmd.log
NodeName=${host} NodeAddr=127.0.0.1 CPUs=$(nproc) RealMemory=${mem} State=UNKNOWN
PartitionName=debug Nodes=${host} Default=YES MaxTime=INFINITE State=UP
EOF
}

wait_for() {  # wait_for SECONDS CMD...: poll until CMD succeeds
  local n=$(( $1 * 4 )); shift
  for _ in $(seq 1 "$n"); do "$@" >/dev/null 2>&1 && return 0; sleep 0.25; done
  echo "slurm_local: timed out waiting for: $*" >&2
  return 1
}

munge_ok() { munge -n | unmunge; }
ctld_up() { scontrol ping | grep -q UP; }
node_idle() { sinfo -h -N -o %T | grep -q idle; }

start() {
  local dir=$1
  for exe in slurmctld slurmd munged sbatch; do
    command -v "$exe" >/dev/null || { echo "slurm_local: $exe not found; run: $0 install" >&2; exit 3; }
  done
  rm -rf "$dir"; mkdir -p "$dir/ctld" "$dir/d"
  dir=$(cd "$dir" && pwd)
  write_conf "$dir"
  if ! munge_ok 2>/dev/null; then
    install -d -o munge -g munge -m 0755 /run/munge
    su -s /bin/sh munge -c /usr/sbin/munged
    wait_for 15 munge_ok
    cp /run/munge/munged.pid "$dir/munged.pid"   # ours: stop it again
  fi
  slurmctld
  wait_for 30 ctld_up
  slurmd
  wait_for 30 node_idle
  echo "slurm_local: cluster up (state in $dir)"
}

stop() {
  local dir=$1 f p
  for f in "$dir/slurmd.pid" "$dir/slurmctld.pid" "$dir/munged.pid"; do
    [ -s "$f" ] || continue
    p=$(cat "$f")
    kill "$p" 2>/dev/null || continue
    for _ in $(seq 1 40); do kill -0 "$p" 2>/dev/null || break; sleep 0.25; done
    kill -0 "$p" 2>/dev/null && kill -9 "$p"
    echo "slurm_local: stopped $(basename "$f" .pid) ($p)"
  done
  if [ -e "$CONF" ] && [ "$(head -n1 "$CONF")" = "$MARK" ]; then rm -f "$CONF"; fi
}

case "${1:-}" in
  install) install_packages ;;
  start|stop) [ $# -eq 2 ] || { echo "usage: $0 $1 DIR" >&2; exit 2; }; "$1" "$2" ;;
  *) echo "usage: $0 install | start DIR | stop DIR" >&2; exit 2 ;;
esac
