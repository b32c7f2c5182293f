"""Fault suite on one of CI's synthetic scenes (config/ci.yaml, deterministic setting on; by
default synthetic_mini, the smallest scene the checks need).

Given a finished reference run of the dataset (``--reference``, the repository root after
`.ci/run` has run it), it runs the same targets again in a scratch folder and checks:

1. a SIGKILL of the whole run in the middle of the dense stage's stereo, then (after
   ``snakemake --unlock``) a rerun with ``--rerun-incomplete``, gives the reference run's
   outputs (errors.csv, the tables, the sparse model, the fused cloud and the map byte for
   byte; poses.csv but for its timing column); the rerun kept the depth maps the killed run
   had written and read them (its job log's count), not computed them again;
2. a second run of the finished target has nothing to do;
3. changing a parameter of one stage re-runs that stage and those after it, and only those
   (a dry run for a mid-pipeline parameter, dense.sor_std_ratio), and a real run of a
   Descriptor-Matcher localization parameter changes errors.csv and leaves the earlier
   outputs untouched.

Each check prints PASS or FAIL; the exit status is the number of failures. Usage:

    python tools/fault_suite.py --reference . --work /tmp/fault_suite [--dataset synthetic_ci]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from descloc.localization import methods

REPO = Path(__file__).resolve().parents[1]
DATASET = "synthetic_mini"  # --dataset
TARGETS = ["table.csv", "plots/top_view.png", "plots/localization.png",
           "plots/cumulative_errors.png", "plots/view.html"]  # fmt: skip
# outputs that must be identical, byte for byte, between two deterministic runs
IDENTICAL = [
    "errors.csv",
    "table.csv",
    "table_all.csv",
    "sparse/model/cameras.bin",
    "sparse/model/images.bin",
    "sparse/model/points3D.bin",
    "dense/fused.ply",
    "dense/fused.ply.vis",
    "dense/map.ply",
]
failures: list[str] = []


def check(ok: bool, what: str, detail: str = "") -> None:
    """Print PASS or FAIL; ``detail`` (short, or the end of a log) is printed on failure."""
    print(f"{'PASS' if ok else 'FAIL'}: {what}", flush=True)
    if not ok:
        if detail:
            print(detail, flush=True)
        failures.append(what)


def snakemake_cmd(work: Path, *args: str, extra_config: Path | None = None) -> list[str]:
    configs = [str(REPO / "config/datasets.yaml"), str(REPO / "config/ci.yaml")]
    if extra_config is not None:
        configs.append(str(extra_config))
    return [
        sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"),
        "--directory", str(work), "--cores", "2", *args, "--configfile", *configs, "--",
        *(f"results/{DATASET}/{t}" for t in TARGETS),
    ]  # fmt: skip


def run(work: Path, *args: str, extra_config: Path | None = None) -> subprocess.CompletedProcess:
    cmd = snakemake_cmd(work, *args, extra_config=extra_config)
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


def override(path: Path, section: str, key: str, value: float | str) -> None:
    """A configuration file that sets one stage parameter of the dataset."""
    path.write_text(json.dumps({"datasets": {DATASET: {"overrides": {section: {key: value}}}}}))


def jobs_of_dry_run(text: str) -> dict[str, int]:
    """The 'Job stats' table of a dry run: rule -> count."""
    jobs: dict[str, int] = {}
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.strip() == "Job stats:":
            for row in lines[i + 3 :]:
                parts = row.split()
                if len(parts) != 2 or parts[0] == "total":
                    break
                jobs[parts[0]] = int(parts[1])
            break
    return jobs


def kill_in_stereo(work: Path, log: Path, min_maps: int = 4, timeout: float = 3600) -> int:
    """Start the run; SIGKILL its whole process group once the stereo has written the
    photometric maps of ``min_maps`` images (and not finished). Returns the images whose
    photometric depth and normal maps were both on disk after the kill: what a resume can
    read (the stereo writes the depth map, then the normal map; a kill between the two leaves
    an image to match again)."""
    stereo = work / "results" / DATASET / "dense" / "workspace" / "stereo"
    maps, stamp = stereo / "depth_maps", stereo / "descloc_stereo.json"

    def whole() -> int:
        if not maps.is_dir():
            return 0
        return sum((stereo / "normal_maps" / p.relative_to(maps)).is_file()
                   for p in maps.rglob("*.photometric.bin"))  # fmt: skip

    with open(log, "w") as out:
        proc = subprocess.Popen(
            snakemake_cmd(work), stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
        t0 = time.time()
        while proc.poll() is None and time.time() - t0 < timeout:
            n = whole()
            done = stamp.is_file() and json.loads(stamp.read_text() or "{}").get("complete")
            if n >= min_maps and not done:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                return whole()
            time.sleep(0.05)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    raise RuntimeError(f"the run ended before the stereo wrote {min_maps} maps (see {log})")


def main() -> int:
    global DATASET
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--reference", type=Path, default=REPO, help="folder of a finished run")
    ap.add_argument("--work", type=Path, required=True, help="scratch folder (emptied first)")
    ap.add_argument("--dataset", default=DATASET, help="a dataset of config/ci.yaml")
    args = ap.parse_args()
    DATASET = args.dataset
    ref = args.reference.resolve() / "results" / DATASET
    work = args.work.resolve()
    if not (ref / "table.csv").is_file():
        print(f"no finished reference run at {ref} (run the reduced scene first)")
        return 1
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    res = work / "results" / DATASET

    # 1. SIGKILL in the middle of the stereo, then resume
    t0 = time.time()
    n = kill_in_stereo(work, work / "killed_run.log")
    print(f"killed the run with {n} images' photometric maps whole ({time.time() - t0:.0f} s)")
    check(not (res / "dense" / "fused.ply").exists(), "the killed stage left no final output")
    # as a user does after a kill: Snakemake's lock is left behind, so unlock, then rerun
    proc = run(work, "--unlock")
    check(proc.returncode == 0, "snakemake --unlock after the kill", proc.stderr[-2000:])
    proc = run(work, "--rerun-incomplete")
    check(proc.returncode == 0, "the rerun after the kill completes", proc.stderr[-2000:])
    if proc.returncode != 0:
        return len(failures)
    mvs = json.loads((res / "dense" / "mvs.json").read_text())
    check(mvs["maps"] == "resumed", "the rerun resumed the killed run's depth maps", mvs["maps"])
    # ... and read them rather than computing them again (the stamp above says only that it
    # could): the CPU stereo's summary in the rerun's job log counts the maps it read
    log = (work / "logs" / "dense_mvs" / f"{DATASET}.log").read_text()
    read = [int(k) for k in re.findall(r"cpu stereo: \d+ images \((\d+) resumed from disk\)", log)]
    check(bool(read) and read[-1] >= n, f"the rerun read the {n} maps the killed run wrote",
          f"the CPU stereo's summaries say {read} maps read from disk")  # fmt: skip
    for rel in IDENTICAL:
        same = (res / rel).read_bytes() == (ref / rel).read_bytes()
        check(same, f"{rel} is identical to the uninterrupted run's")
    for method in methods.names():
        a = pd.read_csv(res / "localize" / method / "poses.csv").drop(columns="seconds")
        b = pd.read_csv(ref / "localize" / method / "poses.csv").drop(columns="seconds")
        check(a.equals(b), f"localize/{method}/poses.csv is identical (but for its timings)")

    # 2. a finished target: nothing to do
    proc = run(work, "-n")
    check("Nothing to be done" in proc.stdout + proc.stderr, "a second run has nothing to do")

    # 3. a parameter of one stage re-runs that stage and those after it, and only those
    over = work / "override.yaml"
    override(over, "dense", "sor_std_ratio", 1.5)
    jobs = jobs_of_dry_run((p := run(work, "-n", extra_config=over)).stdout + p.stderr)
    # the SfM baseline's index and chunks do not depend on the map: 2 chunks, the DM's
    # and the refinement of the DM's poses against the new map: 2 chunks and their merge
    want = {"dense_map": 1, "features3d": 1, "train_pairs": 1, "train_matcher": 1,
            "localize_chunk": 2, "refine_chunk": 2, "localize": 2, "evaluate": 1, "top_view": 1,
            "cumulative_errors": 1, "view3d": 1,
            "localization_figure": 1}  # fmt: skip
    check(jobs == want, f"dense.sor_std_ratio re-runs dense_map and what follows: {jobs}")
    # the paper's points instead of the observations': a setting of the DM's chunks only, that
    # changes its poses for sure (the inlier threshold, tried before, no longer did on this
    # scene once the final Cauchy refinement came: the same poses to the last digit)
    override(over, "localize", "keypoint_positions", "cloud")
    jobs = jobs_of_dry_run((p := run(work, "-n", extra_config=over)).stdout + p.stderr)
    want = {"localize_chunk": 2, "refine_chunk": 2, "localize": 2, "evaluate": 1, "top_view": 1,
            "cumulative_errors": 1, "view3d": 1,
            "localization_figure": 1}  # fmt: skip
    check(jobs == want, f"localize.keypoint_positions re-runs the DM's chunks on: {jobs}")
    refine = work / "refine.yaml"
    override(refine, "refine", "min_inliers", 40)
    jobs = jobs_of_dry_run((p := run(work, "-n", extra_config=refine)).stdout + p.stderr)
    want = {
        "refine_chunk": 2,
        "localize": 1,
        "evaluate": 1,
        "top_view": 1,
        "cumulative_errors": 1,
        "localization_figure": 1,
        "view3d": 1,
    }
    check(jobs == want, f"refine.min_inliers re-runs the refinement only, and what follows: {jobs}")
    upstream = [rel for rel in IDENTICAL if rel.startswith(("sparse/", "dense/"))]
    before = {rel: (res / rel).stat().st_mtime_ns for rel in upstream}
    errors_before = (res / "errors.csv").read_bytes()
    proc = run(work, extra_config=over)
    check(proc.returncode == 0, "the run with the new parameter completes", proc.stderr[-2000:])
    check((res / "errors.csv").read_bytes() != errors_before, "... and changes errors.csv")
    after = {rel: (res / rel).stat().st_mtime_ns for rel in before}
    check(after == before, "... and leaves the sparse and dense outputs untouched")

    print(f"fault suite: {len(failures)} failure(s)" + (f": {failures}" if failures else ""))
    return len(failures)


if __name__ == "__main__":
    sys.exit(main())
