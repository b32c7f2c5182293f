"""What the deterministic setting costs: the sparse stage (COLMAP matching and mapping on one
thread) and the stereo fusion (one thread) against the default (``--threads``), alternated
in the same run, median of ``--repeats``; and whether each setting repeats itself bit for bit.

    python bench/bench_deterministic.py --results results/synthetic_ci --repeats 3

``--results`` is a finished run's ``results/<dataset>`` (its ingested dataset and its dense
workspace are read, nothing there is written).
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import tempfile
import time
from pathlib import Path

import yaml
from _timing import print_repeat

from descloc.config import load_config
from descloc.mvs.dense import FusionOptions
from descloc.mvs.fusion import fuse
from descloc.paths import DatasetPaths
from descloc.steps import sparse

REPO = Path(__file__).resolve().parents[1]


def digest(*paths: Path) -> str:
    sha = hashlib.sha256()
    for p in paths:
        sha.update(p.read_bytes())
    return sha.hexdigest()[:12]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--results", type=Path, required=True, help="results/<dataset> of a run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--features", type=int, default=4096, help="SIFT features (CI: 4096)")
    args = ap.parse_args()
    d = DatasetPaths(args.results.name, base=args.results.parent.parent)
    inputs = {k: getattr(d, k) for k in ("split", "cameras", "gt_poses", "meta", "images")}
    with open(REPO / "config" / "datasets.yaml") as fh:
        defaults = load_config(yaml.safe_load(fh), base_dir=REPO).raw["params"]
    workspace = d.workspace
    times: dict[str, list[float]] = {}
    digests: dict[str, set[str]] = {}
    for rep in range(args.repeats):
        for deterministic in (False, True):
            key = "deterministic" if deterministic else f"default ({args.threads} threads)"
            with tempfile.TemporaryDirectory(prefix="bench_det_") as tmp:
                out = Path(tmp)
                options = {
                    "dataset": d.dataset,
                    "seed": 0,
                    "sparse": {**defaults["sparse"], "max_num_features": args.features},
                    "align": defaults["align"],
                    "deterministic": deterministic,
                }
                t0 = time.perf_counter()
                sparse.main(
                    options,
                    **inputs,
                    model=out / "sparse" / "model",
                    database=out / "sparse" / "database.db",
                    unregistered=out / "sparse" / "unregistered.txt",
                    alignment=out / "sparse" / "alignment.json",
                    threads=args.threads,
                )
                t1 = time.perf_counter()
                threads = 1 if deterministic else args.threads
                fuse(workspace, out / "fused.ply", FusionOptions().to_pycolmap(threads))
                t2 = time.perf_counter()
                times.setdefault(f"sparse, {key}", []).append(t1 - t0)
                times.setdefault(f"fusion, {key}", []).append(t2 - t1)
                model = out / "sparse" / "model"
                digests.setdefault(f"sparse, {key}", set()).add(
                    digest(*(model / f for f in ("cameras.bin", "images.bin", "points3D.bin")))
                )
                digests.setdefault(f"fusion, {key}", set()).add(digest(out / "fused.ply"))
        print_repeat(rep, args.repeats, times)
    print(f"\nmedian seconds over {args.repeats} runs, {args.results}")
    for k, v in times.items():
        n = len(digests[k])
        print(f"  {k:<36s} {statistics.median(v):7.1f}  distinct outputs: {n} of {len(v)} runs")
    for stage in ("sparse", "fusion"):
        base = statistics.median(times[f"{stage}, default ({args.threads} threads)"])
        det = statistics.median(times[f"{stage}, deterministic"])
        print(f"  ratio {stage} deterministic / default: {det / base:.2f}")


if __name__ == "__main__":
    main()
