#!/usr/bin/env bash
# Main job: set up if needed, then run the workflow's default target (the
# embedded synthetic scene; no download). Extra arguments go to snakemake.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/tools/setup.sh"
cd "$ROOT"
snakemake --cores "${CORES:-2}" --rerun-incomplete --printshellcmds "$@"
case " $* " in
  *" -n "* | *" --dry-run "* | *" --dryrun "*) ;;
  *) snakemake --report results/report.html "$@" ;;  # self-contained: tables and figures
esac
"$ROOT/.venv/bin/python" -m descloc.cli summary --targets "$@"  # the datasets of the targets given
