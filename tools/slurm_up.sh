#!/usr/bin/env bash
# A real one-node SLURM cluster on this machine, for CI and for trying profiles/slurm:
# Debian's slurm-wlm (slurmctld + slurmd), slurmdbd with MariaDB for accounting (the
# Snakemake SLURM executor plugin asks sacct for job states) and munge for authentication.
# Installs what is missing, writes the configuration, starts the daemons and waits until
# `sinfo` shows the node idle and `sacct` answers. Needs root (or sudo) and no systemd.
#   bash tools/slurm_up.sh      # then: sinfo; sbatch ...; bash tools/slurm_down.sh
# Everything it writes lives in /etc/slurm, /etc/munge, /var/{spool,log,run}/slurm* and
# MariaDB's slurm_acct_db; tools/slurm_down.sh stops the daemons (and keeps the files).
set -euo pipefail

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "slurm_up: needs root (or sudo)" >&2; exit 1; }
  SUDO=sudo
fi
CLUSTER=descloc
ACCOUNT=descloc
DB_PASS=descloc-slurmdbd   # a local, socket-only MariaDB user on a throw-away cluster
LOGDIR=/var/log/slurm

log() { echo "slurm_up: $*"; }
die() { echo "slurm_up: $*" >&2; for f in "$LOGDIR"/*.log; do [ -f "$f" ] && { echo "--- $f" >&2; tail -n 20 "$f" >&2; }; done; exit 1; }

# ---- packages
need=()
for pair in slurmctld:slurm-wlm slurmd:slurm-wlm slurmdbd:slurmdbd munged:munge mariadbd:mariadb-server sacct:slurm-client; do
  command -v "${pair%%:*}" >/dev/null 2>&1 || [ -x "/usr/sbin/${pair%%:*}" ] || need+=("${pair##*:}")
done
if [ ${#need[@]} -gt 0 ]; then
  mapfile -t need < <(printf '%s\n' "${need[@]}" | sort -u)
  log "installing Debian packages: ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get install -y -q "${need[@]}" >/dev/null 2>&1 \
    || { $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q "${need[@]}" >/dev/null; }
fi

NODE="$(hostname -s)"
CPUS="$(nproc)"
MEM_MB=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))  # 1 GB for the OS

# ---- munge
$SUDO mkdir -p /etc/munge /run/munge /var/lib/munge /var/log/munge
if [ ! -s /etc/munge/munge.key ]; then
  $SUDO dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
fi
$SUDO chown -R munge:munge /etc/munge /run/munge /var/lib/munge /var/log/munge
$SUDO chmod 700 /etc/munge && $SUDO chmod 400 /etc/munge/munge.key
if ! pgrep -x munged >/dev/null; then
  $SUDO runuser -u munge -- /usr/sbin/munged
fi
for _ in $(seq 30); do munge -n </dev/null | unmunge >/dev/null 2>&1 && break; sleep 1; done
munge -n </dev/null | unmunge >/dev/null 2>&1 || die "munge does not answer"

# ---- MariaDB, the accounting database
if ! pgrep -x mariadbd >/dev/null && ! pgrep -x mysqld >/dev/null; then
  $SUDO mkdir -p /run/mysqld && $SUDO chown mysql:mysql /run/mysqld
  [ -d /var/lib/mysql/mysql ] || $SUDO mariadb-install-db --user=mysql >/dev/null
  $SUDO runuser -u mysql -- /usr/sbin/mariadbd --skip-networking=0 --bind-address=127.0.0.1 \
    >"/tmp/slurm_up.mariadb.log" 2>&1 &
fi
for _ in $(seq 60); do $SUDO mariadb -e "select 1" >/dev/null 2>&1 && break; sleep 1; done
$SUDO mariadb -e "select 1" >/dev/null 2>&1 || { cat /tmp/slurm_up.mariadb.log >&2; die "MariaDB did not start"; }
$SUDO mariadb <<SQL
CREATE DATABASE IF NOT EXISTS slurm_acct_db;
CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY '$DB_PASS';
GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost';
FLUSH PRIVILEGES;
SQL

# ---- configuration
$SUDO mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd "$LOGDIR" /run/slurm
changed=0
install_conf() {  # install_conf FILE MODE < content: replace FILE where it differs
  local tmp; tmp="$(mktemp)"; cat >"$tmp"
  if ! $SUDO cmp -s "$tmp" "$1"; then $SUDO install -m "$2" "$tmp" "$1"; changed=1; fi
  rm -f "$tmp"
}
install_conf /etc/slurm/slurmdbd.conf 600 <<CONF
# written by tools/slurm_up.sh
AuthType=auth/munge
DbdHost=localhost
SlurmUser=root
LogFile=$LOGDIR/slurmdbd.log
PidFile=/run/slurm/slurmdbd.pid
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser=slurm
StoragePass=$DB_PASS
StorageLoc=slurm_acct_db
CONF
install_conf /etc/slurm/slurm.conf 644 <<CONF
# written by tools/slurm_up.sh: one node, accounting through slurmdbd
ClusterName=$CLUSTER
SlurmctldHost=$NODE
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
ReturnToService=2
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurm/slurmctld.pid
SlurmdPidFile=/run/slurm/slurmd.pid
SlurmctldLogFile=$LOGDIR/slurmctld.log
SlurmdLogFile=$LOGDIR/slurmd.log
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
AccountingStoreFlags=job_comment
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=30
JobCompType=jobcomp/none
MinJobAge=300
InactiveLimit=0
KillWait=30
Waittime=0
NodeName=$NODE CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=main Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
CONF

# ---- daemons: slurmdbd first (slurmctld registers the cluster with it); daemons left
# running with another configuration are restarted
slurm_running() { for d in slurmd slurmctld slurmdbd; do pgrep -x "$d" >/dev/null && return 0; done; return 1; }
if [ "$changed" = 1 ] && slurm_running; then
  log "configuration changed: restarting the running daemons"
  for d in slurmd slurmctld slurmdbd; do $SUDO pkill -TERM -x "$d" || true; done
  for _ in $(seq 30); do slurm_running || break; sleep 1; done
fi
pgrep -x slurmdbd >/dev/null || $SUDO /usr/sbin/slurmdbd
for _ in $(seq 60); do sacctmgr -n list cluster >/dev/null 2>&1 && break; sleep 1; done
sacctmgr -n list cluster >/dev/null 2>&1 || die "slurmdbd does not answer"
sacctmgr -n list cluster format=cluster%40 | grep -qw "$CLUSTER" || $SUDO sacctmgr -i add cluster "$CLUSTER" >/dev/null
sacctmgr -n list account format=account%40 | grep -qw "$ACCOUNT" \
  || $SUDO sacctmgr -i add account "$ACCOUNT" cluster="$CLUSTER" description=descloc organization=descloc >/dev/null
user="${SUDO_USER:-$(id -un)}"
for u in root "$user"; do
  sacctmgr -n list user "$u" format=user%40 | grep -qw "$u" \
    || $SUDO sacctmgr -i add user "$u" account="$ACCOUNT" cluster="$CLUSTER" >/dev/null
done
pgrep -x slurmctld >/dev/null || $SUDO /usr/sbin/slurmctld
pgrep -x slurmd >/dev/null || $SUDO /usr/sbin/slurmd

for _ in $(seq 60); do
  state="$(sinfo -h -n "$NODE" -o %T 2>/dev/null || true)"
  [ "$state" = "idle" ] && break
  case "$state" in down*|drain*) $SUDO scontrol update nodename="$NODE" state=resume 2>/dev/null || true;; esac
  sleep 1
done
[ "$(sinfo -h -n "$NODE" -o %T 2>/dev/null)" = "idle" ] \
  || die "node $NODE is not idle: $(sinfo -h -N -o '%N %T %E' 2>&1); its jobs (a job recovered from an earlier cluster's state holds it until it ends; scancel it): $(squeue -h -o '%i %j %T %M' 2>&1 | tr '\n' ';')"
sacct -n -X -S now >/dev/null 2>&1 || die "sacct does not answer"
log "cluster $CLUSTER up: node $NODE idle ($CPUS CPUs, $MEM_MB MB), partition main, account $ACCOUNT"
