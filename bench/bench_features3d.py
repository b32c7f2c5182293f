"""Benchmark: 3D SIFT + intensity gradient + RIFT on a map of one million points.

The default cloud is the synthetic scene's laser-scanner cloud (``scanner.ply``, 1,000,000
points; run the workflow's ``results/synthetic/dataset`` first, or pass ``--cloud``). Each
repeat runs :func:`descloc.features3d.features.compute_features3d`
with the default options (lengths in
units of the median spacing h: s0 2h, 4 octaves x 4 scales, gradient 3h, RIFT 8h) and reports
the median seconds per part. The baseline in the same run is the same chain on a random 10%
subsample (h measured on it), so the ratio says how the cost scales with the map size on this
machine state. Not a test: these machines are shared and noisy.

    .venv/bin/python bench/bench_features3d.py --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from descloc.features3d.features import Features3DOptions, compute_features3d
from descloc.pointcloud.formats import read_point_cloud

REPO = Path(__file__).resolve().parents[1]


def run(cloud, options: Features3DOptions) -> dict[str, float]:
    t0 = time.perf_counter()
    f = compute_features3d(cloud, options)
    out = dict(f.meta["seconds"])
    out["total"] = time.perf_counter() - t0
    out["keypoints"] = float(len(f))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cloud", type=Path, default=REPO / "results/synthetic/dataset/scanner.ply")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--detector", default="sift3d", choices=["sift3d", "harris3d"])
    args = ap.parse_args()
    if not args.cloud.is_file():
        raise SystemExit(
            f"No cloud at {args.cloud}: run `snakemake results/synthetic/dataset/"
            "dataset.json` first, or pass --cloud"
        )
    cloud = read_point_cloud(args.cloud)
    rng = np.random.default_rng(0)
    small = cloud.subset(rng.choice(len(cloud), len(cloud) // 10, replace=False))
    options = Features3DOptions(detector=args.detector)
    full, base = [], []
    for _ in range(args.repeats):
        base.append(run(small, options))
        full.append(run(cloud, options))
    print(
        f"cloud {args.cloud} ({len(cloud):,} points), detector {args.detector}, "
        f"{args.repeats} repeats"
    )
    for name, rows, n in (
        ("10% subsample (baseline)", base, len(small)),
        ("full", full, len(cloud)),
    ):
        med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
        spread = max(r["total"] for r in rows) - min(r["total"] for r in rows)
        print(
            f"  {name:25s} {n:>9,} pts: total {med['total']:6.1f} s (spread {spread:.1f}) = "
            f"detect {med['detect']:.1f} + gradient {med['gradient']:.1f} + rift "
            f"{med['descriptor']:.1f}; {med['keypoints']:.0f} keypoints"
        )
    ratio = statistics.median(r["total"] for r in full) / statistics.median(
        r["total"] for r in base
    )
    print(f"  ratio full / 10% subsample: {ratio:.2f} (10x the points)")


if __name__ == "__main__":
    main()
