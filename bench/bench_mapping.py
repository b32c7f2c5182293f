"""Benchmark: COLMAP's mapping alone, on one already matched database, with several mappers:
wall time, models, registered images, and the largest model's camera errors against the
ground truth after the sparse stage's alignment (train centres only).

    .venv/bin/python bench/bench_mapping.py --database results/X/sparse/database.db \\
        --results results/X --mappers incremental incremental_pruned global

Mappers: ``incremental`` is the sparse stage's (``sparse.global_ba_ratio`` 1.5, intrinsics
held fixed); ``incremental_pruned`` the same with COLMAP's
``ba_global_ignore_redundant_points3D`` (global bundle adjustments on a subset of the points
that still covers every image); ``global`` COLMAP's global mapper (GLOMAP), on the CPU.
The database is copied first (mapping reads it only). ``--results`` is a run's
``results/<dataset>`` (its ``dataset/`` is read). Not a test: these machines are shared and
noisy; one run per mapper, in the order given.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
import zlib  # noqa: F401  (before pycolmap: see descloc/__init__.py)
from pathlib import Path

import pycolmap

from descloc.datasets.base import read_gt_poses, read_split
from descloc.sfm.align import AlignOptions, align_to_ground_truth
from descloc.sfm.incremental import SparseOptions, incremental_mapping_options


def mapping_options(mapper: str, *, threads: int, seed: int):
    if mapper == "global":
        o = pycolmap.GlobalPipelineOptions()
        o.num_threads = o.mapper.num_threads = threads
        o.random_seed = o.mapper.random_seed = seed
        o.mapper.global_positioning.use_gpu = False
        o.mapper.bundle_adjustment.ceres.use_gpu = False
        ba = o.mapper.bundle_adjustment
        ba.refine_focal_length = ba.refine_principal_point = ba.refine_extra_params = False
        return o
    o = incremental_mapping_options(
        SparseOptions(num_threads=threads, seed=seed), fixed_intrinsics=True
    )
    if mapper == "incremental_pruned":
        o.mapper.ba_global_ignore_redundant_points3D = True
    elif mapper != "incremental":
        raise SystemExit(f"unknown mapper {mapper!r}")
    return o


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--database", type=Path, required=True)
    ap.add_argument("--results", type=Path, required=True)
    ap.add_argument("--mappers", nargs="+", default=["incremental", "incremental_pruned"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    data = args.results / "dataset"
    gt = read_gt_poses(data / "gt_poses.csv")
    split = read_split(data / "split.csv")
    train = set(split.image[split.split == "train"])
    for mapper in args.mappers:
        with tempfile.TemporaryDirectory(prefix="bench_mapping-") as tmp:
            db = Path(tmp) / "database.db"
            shutil.copy(args.database, db)
            (Path(tmp) / "sparse").mkdir()
            options = mapping_options(mapper, threads=args.threads, seed=args.seed)
            run = pycolmap.global_mapping if mapper == "global" else pycolmap.incremental_mapping
            t0 = time.perf_counter()
            models = run(db, data / "images", Path(tmp) / "sparse", options=options)
            seconds = time.perf_counter() - t0
        best = max(models.values(), key=lambda r: r.num_reg_images())
        report = align_to_ground_truth(best, gt, train=train, options=AlignOptions())
        row = {
            "mapper": mapper,
            "seconds": round(seconds, 1),
            "models": sorted((r.num_reg_images() for r in models.values()), reverse=True),
            "points": best.num_points3D(),
            "alignment_inliers": report["inliers"],
            "train_centres": report["train_centres_used"],
            "train": report["train"],
            "query": report["query"],
        }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
