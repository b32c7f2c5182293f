"""Benchmark: COLMAP's mapping alone, on one already matched database, with several mappers:
wall time, models, registered images, and the largest model's camera errors against the
ground truth after the sparse stage's alignment (train centres only).

    .venv/bin/python bench/bench_mapping.py --database results/X/sparse/database.db \\
        --results results/X --mappers incremental hierarchical global

Mappers: ``incremental`` and ``hierarchical`` are the sparse stage's (``sparse.mapper``, its
defaults, intrinsics held fixed); ``incremental_pruned`` the same with COLMAP's
``ba_global_ignore_redundant_points3D`` (global bundle adjustments on a subset of the points
that still covers every image); ``hierarchical`` takes its cluster size from
``--leaf-images``; ``global`` is COLMAP's global mapper (GLOMAP), on the CPU.
``--ba-ratio``, ``--ba-tolerance`` and ``--direct-solver-max-images`` are
``sparse.global_ba_ratio``, ``sparse.global_ba_tolerance`` and
``sparse.direct_solver_max_images`` (another limit than COLMAP's 1000 runs the incremental
mapper's loop from descloc.sfm.controller).
The database is copied first (mapping reads it only). ``--results`` is a run's
``results/<dataset>`` (its ``dataset/`` is read). Not a test: these machines are shared and
noisy; one run per mapper, in the order given.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
import time
import zlib  # noqa: F401  (before pycolmap: see descloc/__init__.py)
from pathlib import Path

import pycolmap

from descloc.data import read_gt_poses, read_split
from descloc.sfm.align import AlignOptions, align_to_ground_truth
from descloc.sfm.controller import COLMAP_DIRECT_SOLVER_MAX_IMAGES
from descloc.sfm.incremental import SparseOptions, incremental_mapping_options, map_sparse


def run_mapper(mapper: str, database: Path, images: Path, out: Path, args) -> dict:
    """One mapper's models (the sparse stage's own code for incremental and hierarchical)."""
    options = SparseOptions(
        num_threads=args.threads,
        seed=args.seed,
        global_ba_ratio=args.ba_ratio,
        global_ba_tolerance=args.ba_tolerance,
        direct_solver_max_images=args.direct_solver_max_images,
        min_num_matches=args.min_num_matches,
    )
    if mapper in ("incremental", "hierarchical"):
        options.mapper = mapper
        options.hierarchical_leaf_images = args.leaf_images
        return map_sparse(database, images, out, options, fixed_intrinsics=True)
    if mapper == "incremental_pruned":
        o = incremental_mapping_options(options, fixed_intrinsics=True)
        o.mapper.ba_global_ignore_redundant_points3D = True
        return pycolmap.incremental_mapping(database, images, out, options=o)
    if mapper == "global":
        g = pycolmap.GlobalPipelineOptions()
        g.num_threads = g.mapper.num_threads = args.threads
        g.random_seed = g.mapper.random_seed = args.seed
        g.mapper.global_positioning.use_gpu = False
        g.mapper.bundle_adjustment.ceres.use_gpu = False
        ba = g.mapper.bundle_adjustment
        ba.refine_focal_length = ba.refine_principal_point = ba.refine_extra_params = False
        return pycolmap.global_mapping(database, images, out, options=g)
    raise SystemExit(f"unknown mapper {mapper!r}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--database", type=Path, required=True)
    ap.add_argument("--results", type=Path, required=True)
    ap.add_argument("--mappers", nargs="+", default=["incremental", "incremental_pruned"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--leaf-images", type=int, default=500)  # COLMAP's default
    ap.add_argument("--ba-tolerance", type=float, default=0.0)  # sparse.global_ba_tolerance
    ap.add_argument("--ba-ratio", type=float, default=SparseOptions().global_ba_ratio)
    ap.add_argument(  # sparse.direct_solver_max_images (COLMAP's 1000: COLMAP's own loop)
        "--direct-solver-max-images", type=int, default=COLMAP_DIRECT_SOLVER_MAX_IMAGES
    )
    ap.add_argument(  # sparse.min_num_matches
        "--min-num-matches", type=int, default=SparseOptions().min_num_matches
    )
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    logging.getLogger("descloc.sfm.controller").setLevel(logging.DEBUG)  # its refinements' times
    data = args.results / "dataset"
    gt = read_gt_poses(data / "gt_poses.csv")
    split = read_split(data / "split.csv")
    train = set(split.image[split.split == "train"])
    for mapper in args.mappers:
        with tempfile.TemporaryDirectory(prefix="bench_mapping-") as tmp:
            db = Path(tmp) / "database.db"
            shutil.copy(args.database, db)
            (Path(tmp) / "sparse").mkdir()
            t0 = time.perf_counter()
            models = run_mapper(mapper, db, data / "images", Path(tmp) / "sparse", args)
            seconds = time.perf_counter() - t0
        best = max(models.values(), key=lambda r: r.num_reg_images())
        report = align_to_ground_truth(best, gt, train=train, options=AlignOptions())
        row = {
            "mapper": mapper,
            "ba_ratio": args.ba_ratio,
            "ba_tolerance": args.ba_tolerance,
            "direct_solver_max_images": args.direct_solver_max_images,
            "min_num_matches": args.min_num_matches,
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
