"""Check a workflow run made through profiles/slurm against SLURM's own accounting and,
given one, against a local run of the same configuration.

    python tools/check_slurm_run.py --plan plan.txt --since 2026-12-15T10:00:00 \\
        --results WORKDIR/results/synthetic_mini [--reference results/synthetic_mini]

``--plan`` is the listing of ``snakemake -n --forceall --profile profiles/slurm ...`` for the
same targets (what should have run). From ``sacct`` (jobs started since ``--since``) it
checks that every planned job that is not a localrule ran as exactly one SLURM job (the
plugin's comment ``rule_<rule>_wildcards_<values>`` names it), COMPLETED with exit code 0,
allocated the planned threads and asked for the planned memory; that no other job ran
(so run it before other SLURM jobs start); that the run's tables and errors exist; and, with
``--reference``, that they are byte for byte those of that local run (the configuration
must be deterministic). CI gives no ``--reference``: its fault suite runs the same scene
locally and compares every output with this run's (docs/development.md). Exits 1 naming
what differs.
"""

from __future__ import annotations

import argparse
import collections
import subprocess
import sys
from pathlib import Path

from descloc.scheduling import planned_jobs

COMPARED = ("table.csv", "table_all.csv", "errors.csv")


def sacct_jobs(since: str) -> list[dict[str, str]]:
    fields = ["JobID", "Comment", "State", "ExitCode", "AllocCPUS", "ReqMem"]
    out = subprocess.run(
        ["sacct", "-n", "-P", "-X", "-a", "-S", since, "-o", ",".join(fields)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return [dict(zip(fields, line.split("|"), strict=True)) for line in out.splitlines() if line]


def job_key(rule: str, wildcards: str) -> str:
    """The executor plugin's comment for a job: rule_<rule>, and _wildcards_<values joined
    by _> where it has wildcards (values in the rule's order, as the dry run lists them)."""
    values = [kv.split("=", 1)[1] for kv in wildcards.split(", ")] if wildcards else []
    return f"rule_{rule}" + (f"_wildcards_{'_'.join(values)}" if values else "")


def req_mem_mb(text: str) -> int:
    """sacct's ReqMem (``8480M``, ``12G``) in MB."""
    units = {"K": 1 / 1024, "M": 1, "G": 1024, "T": 1024 * 1024}
    return round(float(text[:-1]) * units[text[-1]]) if text and text[-1] in units else int(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--plan", type=Path, required=True)
    ap.add_argument("--since", required=True, help="sacct -S: when the SLURM run started")
    ap.add_argument("--results", type=Path, required=True, help="results/<dataset> of the run")
    ap.add_argument("--reference", type=Path, help="results/<dataset> of a local run")
    args = ap.parse_args()
    problems: list[str] = []

    planned = [j for j in planned_jobs(args.plan.read_text()) if not j["local"]]
    want = {job_key(j["rule"], j["wildcards"]): j for j in planned}
    ran = collections.defaultdict(list)
    for row in sacct_jobs(args.since):
        ran[row["Comment"]].append(row)
    for key, job in sorted(want.items()):
        rows = ran.pop(key, [])
        if len(rows) != 1:
            problems.append(f"{key}: {len(rows)} SLURM jobs, expected 1")
            continue
        row = rows[0]
        if row["State"] != "COMPLETED" or row["ExitCode"] != "0:0":
            problems.append(f"{key}: SLURM job {row['JobID']} {row['State']} {row['ExitCode']}")
        if int(row["AllocCPUS"]) != job["threads"]:
            problems.append(f"{key}: {row['AllocCPUS']} CPUs, planned {job['threads']} threads")
        mem = int(job["resources"].get("mem_mb", 0))
        if mem and req_mem_mb(row["ReqMem"]) < mem:
            problems.append(f"{key}: asked SLURM for {row['ReqMem']}, planned {mem} MB")
    for key, rows in sorted(ran.items()):
        problems.append(f"unplanned SLURM jobs {key!r}: {[r['JobID'] for r in rows]}")
    for name in COMPARED:
        a = args.results / name
        b = args.reference / name if args.reference else None
        if not a.is_file() or (b is not None and not b.is_file()):
            problems.append(f"{name}: missing ({a}" + (f" or {b})" if b else ")"))
        elif b is not None and a.read_bytes() != b.read_bytes():
            problems.append(f"{name}: the SLURM run's differs from the local run's ({a}, {b})")

    n_jobs = len(want)
    rules = collections.Counter(j["rule"] for j in planned)
    print(f"check_slurm_run: {n_jobs} planned cluster jobs ({dict(rules)})")
    if problems:
        print("check_slurm_run: FAILED\n  " + "\n  ".join(problems), file=sys.stderr)
        return 1
    compared = ("equal the local run's byte for byte" if args.reference
                else "written (no local run given to compare)")  # fmt: skip
    print(f"check_slurm_run: each ran as one COMPLETED SLURM job with its planned CPUs and "
          f"memory; {', '.join(COMPARED)} {compared}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
