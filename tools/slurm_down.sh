#!/usr/bin/env bash
# Stops the one-node SLURM cluster of tools/slurm_up.sh: cancels its jobs, then stops slurmd,
# slurmctld, slurmdbd, MariaDB and munged (configuration, database and logs are kept, so that
# slurm_up.sh brings the same cluster back).
set -uo pipefail
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO=sudo
command -v scancel >/dev/null && $SUDO scancel --full --quiet --user="${SUDO_USER:-$(id -un)}" 2>/dev/null
stop() {  # name: TERM, wait up to 20 s, then KILL
  pgrep -x "$1" >/dev/null || return 0
  $SUDO pkill -TERM -x "$1"
  for _ in $(seq 20); do pgrep -x "$1" >/dev/null || return 0; sleep 1; done
  $SUDO pkill -KILL -x "$1"
}
for daemon in slurmd slurmctld slurmdbd mariadbd mysqld munged; do stop "$daemon"; done
echo "slurm_down: stopped"
