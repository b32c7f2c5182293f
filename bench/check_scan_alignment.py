"""Check a finished ``align.method: scan`` run against the ground truth it never saw: the
camera centres of ``align/model`` (the reconstruction registered to the scan) against the
dataset's ``gt_poses.csv``, and the similarity still left between them (its scale says how
far the registration's scale is off).

    .venv/bin/python bench/check_scan_alignment.py --results results/synthetic_photos
    .venv/bin/python bench/check_scan_alignment.py --results results/site \
        --ground-truth site/ground_truth.csv --max-centre-error 0.015

``--ground-truth`` also checks what leaves the project in the user's frame (survey coordinates
too): each method's poses.csv against that file, the user's own ground truth (read in float64,
never ingested), must give the errors errors.csv reports (computed in the local frame) to
1 mm, and alignment.json's similarity must take the aligned model's cameras onto it.
"""

from __future__ import annotations

import argparse
import json
import zlib  # noqa: F401  (before pycolmap: see descloc/__init__.py)
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap

from descloc.data import images_in, read_gt_poses, read_meta, read_split
from descloc.localization.results import is_registered
from descloc.paths import DatasetPaths
from descloc.utils.frame import offset_of
from descloc.utils.geometry import Pose, rotation_error_deg


def user_frame_problems(d: DatasetPaths, truth: Path, rec: pycolmap.Reconstruction) -> list[str]:
    """What the outputs in the user's frame get wrong against ``truth`` (the user's own
    ground_truth.csv): poses.csv's centres and errors against errors.csv's, and the aligned
    model's cameras moved by alignment.json's frame_offset."""
    user = read_gt_poses(truth)
    offset = offset_of(read_meta(d.meta))
    errors = pd.read_csv(d.errors, dtype={"image": str})
    column = next(c for c in errors.columns if c.startswith("position_error"))
    problems = []
    for method in errors.method.unique():
        poses = pd.read_csv(d.poses(method), dtype={"image": str})
        rows = poses[poses.registered.map(is_registered)]
        mine = errors[errors.method == method].set_index("image")[column]
        worst = 0.0
        for r in rows.itertuples(index=False):
            centre = np.array([r.cx, r.cy, r.cz])
            from_t = Pose.from_quat_t([r.qw, r.qx, r.qy, r.qz], [r.tx, r.ty, r.tz]).center
            error = float(np.linalg.norm(centre - user[r.image].center))
            worst = max(worst, abs(error - mine[r.image]), float(np.linalg.norm(from_t - centre)))
        if not len(rows):
            print(f"  {method}: no registered query in poses.csv")
            continue
        print(
            f"  {method}: {len(rows)} poses.csv rows in the user's frame (|c| up to "
            f"{np.abs(rows[['cx', 'cy', 'cz']].to_numpy()).max():.6g}), their errors against "
            f"{truth.name} equal errors.csv's to {worst:.2g}"
        )
        if worst > 1e-3:
            problems.append(f"{method}: poses.csv against {truth} is off errors.csv by {worst:.3g}")
    ingested = read_gt_poses(d.gt_poses)  # the local frame's, made at ingest
    pairs = [(im.name, im.projection_center()) for im in rec.images.values()
             if im.has_pose and im.name in user]  # fmt: skip
    err = np.median([np.linalg.norm(c + offset - user[n].center) for n, c in pairs])
    local = np.median([np.linalg.norm(c - ingested[n].center) for n, c in pairs])
    print(f"  aligned model + frame_offset against {truth.name}: median centre error {err:.4f}")
    if abs(err - local) > 1e-3:
        problems.append(f"the aligned model's error in the user's frame {err:.4g} != {local:.4g}")
    return problems


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--results", type=Path, required=True, help="results/<dataset> of a run")
    ap.add_argument(
        "--max-centre-error",
        type=float,
        default=None,
        help="exit 1 when the median camera centre error exceeds this",
    )
    ap.add_argument(
        "--max-scale-error",
        type=float,
        default=None,
        help="exit 1 when the scale left is off 1 by more than this share",
    )
    ap.add_argument(
        "--ground-truth",
        type=Path,
        default=None,
        help="the user's ground_truth.csv (their frame): check poses.csv and errors.csv on it",
    )
    args = ap.parse_args()
    d = DatasetPaths(args.results.name, base=args.results.parent.parent)
    gt = read_gt_poses(d.gt_poses)
    if not gt:
        raise SystemExit(f"{d.gt_poses}: no ground truth to check against")
    train = set(images_in(read_split(d.split), "train"))
    rec = pycolmap.Reconstruction(str(d.scan_model))
    rows = []
    for im in rec.images.values():
        if im.has_pose and im.name in gt:
            rows.append(
                (
                    im.name,
                    im.projection_center(),
                    gt[im.name].center,
                    rotation_error_deg(gt[im.name].R, im.cam_from_world().rotation.matrix()),
                )
            )
    names = [r[0] for r in rows]
    est = np.array([r[1] for r in rows])
    ref = np.array([r[2] for r in rows])
    err = np.linalg.norm(est - ref, axis=1)
    rot = np.array([r[3] for r in rows])
    left = pycolmap.estimate_sim3d(est, ref)
    report = json.loads(d.scan_alignment.read_text())
    print(
        f"{d.dataset}: registration scale {report['scale']:.6g}, fitness "
        f"{report['fitness']:.3f}, inlier RMSE {report['inlier_rmse']:.4g}, overlap "
        f"{report['overlap']:.3f}"
    )
    for split in ("train", "query"):
        m = np.array([(n in train) == (split == "train") for n in names])
        if m.any():
            print(
                f"  {split}: {m.sum()} cameras, centre error median {np.median(err[m]):.4f} "
                f"max {err[m].max():.4f}, rotation median {np.median(rot[m]):.3f} deg"
            )
    print(
        f"  similarity left between the aligned centres and the ground truth: scale "
        f"{left.scale:.5f} ({abs(left.scale - 1) * 100:.3f} % off)"
    )
    failed = []
    if args.max_centre_error is not None and np.median(err) > args.max_centre_error:
        failed.append(f"median centre error {np.median(err):.4f} > {args.max_centre_error}")
    if args.max_scale_error is not None and abs(left.scale - 1) > args.max_scale_error:
        failed.append(f"scale off by {abs(left.scale - 1):.4%} > {args.max_scale_error:.2%}")
    if args.ground_truth is not None:
        failed += user_frame_problems(d, args.ground_truth, rec)
    if failed:
        raise SystemExit(f"{d.dataset}: the alignment to the scan fails: {'; '.join(failed)}")


if __name__ == "__main__":
    main()
