"""Benchmark: render-and-match refinement of a finished run's Descriptor-Matcher poses against
its dense map (``descloc.localization.render_match``), per query: position and rotation
error before and after, whether the verification kept the pose, and the time split (render,
SIFT, matching, pose), with medians over ``--repeats`` runs.

    .venv/bin/python bench/bench_refine.py --results results/synthetic_ci --repeats 1

``--results`` is a finished run's ``results/<dataset>`` (its dataset, dense map,
localize/descriptor_matcher/poses.csv and, for ``points: sfm``, the SfM baseline's index and
the Descriptor-Matcher's query SIFT, ``chunks/*.features.npz``, are read; nothing is
written). Not a test: these
machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from descloc import data as dataset
from descloc.evaluation.error_plots import registered_poses
from descloc.localization import methods
from descloc.localization.guided import IndexedPoints
from descloc.localization.localizers import query_camera
from descloc.localization.render_match import (
    RenderMatcher,
    RenderMatchOptions,
    map_spacing,
    read_grey,
)
from descloc.localization.results import read_features
from descloc.localization.sfm_baseline import BaselineIndex
from descloc.paths import DatasetPaths
from descloc.pointcloud.formats import read_point_cloud
from descloc.utils.frame import offset_of
from descloc.utils.geometry import Pose, rotation_error_deg

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--results", type=Path, required=True, help="results/<dataset> of a run")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=RenderMatchOptions.max_rounds)
    ap.add_argument("--max-image-size", type=int, default=RenderMatchOptions.max_image_size)
    ap.add_argument("--extractor", default=RenderMatchOptions.extractor)
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="other RenderMatchOptions fields, e.g. contrast_threshold=0.02",
    )
    ap.add_argument("--wrong", type=float, default=None, metavar="SPACINGS",
                    help="verification check: start from each DM pose moved this many map "
                    "spacings (random direction, seed 0) and turned 5 degrees")  # fmt: skip
    args = ap.parse_args()
    d = DatasetPaths(args.results.name, base=args.results.parent.parent)
    cloud = read_point_cloud(d.map)
    spacing = map_spacing(d.map_report)  # as the step
    gt = dataset.read_gt_poses(d.gt_poses)
    cams = (
        dataset.read_cameras(d.cameras)
        if dataset.has_file(dataset.read_meta(d.meta), "cameras")
        else None
    )
    import pycolmap

    model = pycolmap.Reconstruction(str(d.model))
    dm = registered_poses(d.poses(methods.PAPER), offset_of(dataset.read_meta(d.meta)))
    extra = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    options = RenderMatchOptions(
        max_rounds=args.rounds,
        max_image_size=args.max_image_size,
        extractor=args.extractor,
        **extra,
    )
    indexed, features = None, {}
    if options.points == "sfm":  # as the step: the SfM baseline's index, the DM's query SIFT
        index = BaselineIndex.load(d.baseline_index)
        indexed = IndexedPoints(index.points3D, index.obs_point, index.descriptors())
        for chunk in sorted(d.chunk(methods.PAPER, 0).parent.glob("*.features.npz")):
            features.update(read_features(chunk))
    matcher = RenderMatcher(cloud.points, cloud.colors, spacing, options, indexed=indexed)
    print(f"{d.dataset}: map {len(cloud)} points, spacing {spacing:.4g}; {len(dm)} DM poses")
    rows = []
    queries = dataset.images_in(dataset.read_split(d.split), "query")
    if args.wrong is not None:
        from scipy.spatial.transform import Rotation

        rng = np.random.default_rng(0)
        for name, pose in list(dm.items()):
            axis, offset = rng.normal(size=3), rng.normal(size=3)
            turn = Rotation.from_rotvec(np.radians(5.0) * axis / np.linalg.norm(axis))
            move = args.wrong * spacing * offset / np.linalg.norm(offset)
            dm[name] = Pose.from_center(turn.as_matrix() @ pose.R, pose.center + move)
    first = next((n for n in queries if n in dm), None)
    if first is not None:  # warm-up, not timed: numba's cached kernels load on the first call
        matcher.refine(read_grey(d.images / first), query_camera(first, cams, model), dm[first],
                       features.get(first))  # fmt: skip
    for name in queries:
        if name not in dm:
            print(f"  {name}: not registered by the Descriptor-Matcher")
            continue
        camera = query_camera(name, cams, model)
        times: dict[str, list[float]] = {}
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            image = read_grey(d.images / name)  # the step reads it too, within its time
            times.setdefault("read", []).append(time.perf_counter() - t0)
            res = matcher.refine(image, camera, dm[name], features.get(name))
            for k, v in res.seconds.items():
                times.setdefault(k, []).append(v)
        before = float(np.linalg.norm(dm[name].center - gt[name].center))
        rot0 = rotation_error_deg(gt[name].R, dm[name].R)
        if res.registered:
            after = float(np.linalg.norm(res.cam_from_world.center - gt[name].center))
            rot1 = rotation_error_deg(gt[name].R, res.cam_from_world.R)
        else:
            after = rot1 = float("nan")
        med = {k: statistics.median(v) for k, v in times.items()}
        rows.append((before, after, sum(med.values())))
        print(
            f"  {name}: {before:.4f} -> {after:.4f} m, {rot0:.3f} -> {rot1:.3f} deg, "
            f"{res.inliers}/{res.matches} inliers (first round {res.first_inliers}), "
            f"{res.rounds} rounds (moves {[round(m, 2) for m in res.moves]} spacings), "
            f"{sum(med.values()):.2f} s "
            f"{ {k: round(v, 2) for k, v in med.items()} } {res.reason}"
        )
    if rows:
        b, a, t = (np.array(c, dtype=float) for c in zip(*rows, strict=True))
        kept = np.isfinite(a)
        worse = kept & (a > b)
        print(
            f"median position error: DM {np.median(b):.4f}, refined {np.nanmedian(a):.4f} "
            f"({kept.sum()}/{len(a)} kept; worse on {worse.sum()}"
            + (f", by {', '.join(f'{x:.4f}' for x in (a - b)[worse])}" if worse.any() else "")
            + f"); rejected: {(~kept).sum()} (their DM errors: {b[~kept].round(4).tolist()})"
        )
        print(f"median refinement time {np.median(t):.2f} s per query ({args.repeats} repeats)")
        for method in (methods.PAPER, methods.BASELINE):
            seconds = pd.read_csv(d.poses(method)).seconds
            print(f"  {method} in the run's poses.csv: median {seconds.median():.2f} s per query")


if __name__ == "__main__":
    main()
