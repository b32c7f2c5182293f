"""Benchmark: the main job (``bash tools/run.sh``: the workflow's default target, then its
report) from a clean ``results/``, ``--repeats`` times, with the median wall time and each
rule's median time (the sum of its jobs' Snakemake benchmark files), and the median position
errors of the run's table, so that a speed-up can be seen not to cost accuracy.

    .venv/bin/python bench/bench_main_job.py --repeats 3
    .venv/bin/python bench/bench_main_job.py --repeats 3 --baseline-configfile before.yaml \\
        --configfile after.yaml     # interleaved runs of both, and the ratio of medians
    .venv/bin/python bench/bench_main_job.py --repeats 2 --baseline-configfile before.yaml \
        --baseline-env OMP_WAIT_POLICY=     # the baseline also with these environment values

Every run is in a new scratch working directory (``--directory``; nothing of this checkout's
``results/`` is read), with ``--cores`` (default 2). With a baseline, the runs alternate
baseline, candidate, ... so that both see the same machine state, and the ratio of their
median wall times is printed. Not a test: these machines are shared and noisy; say what else
was running beside the numbers.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


def run_once(
    work: Path, cores: int, configfiles: list[Path], targets: list[str], env: dict[str, str]
) -> dict:
    """One main job in ``work`` (``env`` over this process's environment): wall seconds,
    seconds per rule, the tables' medians."""
    config = ["--configfile", str(REPO / "config/datasets.yaml"), *map(str, configfiles)]
    base = [str(SNAKEMAKE), "--snakefile", str(REPO / "Snakefile"), "--directory", str(work),
            *config]  # fmt: skip
    env = {**os.environ, "PATH": f"{SNAKEMAKE.parent}:{os.environ.get('PATH', '')}", **env}
    log = work / "bench_main_job.log"
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with log.open("w") as out:
        for cmd in (
            [*base, "--cores", str(cores), "--rerun-incomplete", "--", *targets],
            [*base, "--report", str(work / "results/report.html"), "--", *targets],
        ):
            proc = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, check=False)
            if proc.returncode != 0:
                raise SystemExit(f"bench_main_job: {' '.join(cmd)} failed; see {log}")
    wall = time.perf_counter() - t0
    per_rule: dict[str, float] = defaultdict(float)
    for tsv in sorted((work / "benchmarks").glob("*/*.tsv")):
        with tsv.open() as f:
            rows = list(csv.DictReader(f, delimiter="\t"))
        per_rule[tsv.parent.name] += float(rows[-1]["s"])
    medians = {}
    for table in sorted((work / "results").glob("*/table.csv")):
        t = pd.read_csv(table).set_index("error")
        medians[table.parent.name] = {
            "position_m": float(t.loc["position", "median"]),
            "angle_deg": float(t.loc["angle", "median"]),
            "registered": "{}/{}".format(*t.loc["position", ["registered", "queries"]]),
        }
    return {"wall": wall, "rules": dict(per_rule), "tables": medians}


def summarise(name: str, runs: list[dict]) -> float:
    walls = [r["wall"] for r in runs]
    wall = statistics.median(walls)
    print(f"\n{name}: {len(runs)} runs, median wall {wall / 60:.2f} min "
          f"({', '.join(f'{w / 60:.2f}' for w in walls)} min)")  # fmt: skip
    rules = sorted({k for r in runs for k in r["rules"]})
    stage = {k: statistics.median(r["rules"].get(k, 0.0) for r in runs) for k in rules}
    for k in sorted(stage, key=stage.get, reverse=True):
        print(f"  {k:<20} median {stage[k]:7.1f} s")
    for dataset in sorted({d for r in runs for d in r["tables"]}):
        vals = [r["tables"][dataset] for r in runs if dataset in r["tables"]]
        pos = statistics.median(v["position_m"] for v in vals)
        ang = statistics.median(v["angle_deg"] for v in vals)
        print(f"  table {dataset}: median position error {pos:.4g} m, angle {ang:.4g} deg "
              f"(median of runs), registered {[v['registered'] for v in vals]}")  # fmt: skip
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument(
        "--configfile",
        type=Path,
        nargs="*",
        default=[],
        help="configuration merged over config/datasets.yaml (the candidate)",
    )
    ap.add_argument(
        "--baseline-configfile",
        type=Path,
        nargs="*",
        default=None,
        help="a baseline's configuration, run interleaved with the candidate",
    )
    ap.add_argument(
        "--baseline-env",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="environment values of the baseline's runs (an empty VALUE is set empty)",
    )
    ap.add_argument("--targets", nargs="*", default=[], help="default: the default target")
    ap.add_argument("--keep", action="store_true", help="keep the scratch directories")
    args = ap.parse_args()
    variants = {"candidate": ([p.resolve() for p in args.configfile], {})}
    if args.baseline_configfile is not None or args.baseline_env:
        env = dict(item.split("=", 1) for item in args.baseline_env)
        files = [p.resolve() for p in args.baseline_configfile or []]
        variants = {"baseline": (files, env), **variants}
    runs: dict[str, list[dict]] = {k: [] for k in variants}
    scratch = Path(tempfile.mkdtemp(prefix="bench_main_job-"))
    for rep in range(args.repeats):
        for name, (files, env) in variants.items():
            work = scratch / f"{name}-{rep}"
            result = run_once(work, args.cores, files, args.targets, env)
            runs[name].append(result)
            print(f"repeat {rep + 1}/{args.repeats} {name}: {result['wall'] / 60:.2f} min",
                  flush=True)  # fmt: skip
            if not args.keep:
                subprocess.run(["rm", "-rf", str(work)], check=False)
    walls = {name: summarise(name, r) for name, r in runs.items()}
    if "baseline" in walls:
        print(f"\ncandidate / baseline median wall: {walls['candidate'] / walls['baseline']:.3f}")
    if args.keep:
        print(f"scratch directories kept in {scratch}")


if __name__ == "__main__":
    main()
