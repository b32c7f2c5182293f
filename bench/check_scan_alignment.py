"""Check a finished ``align.method: scan`` run against the ground truth it never saw: the
camera centres of ``align/model`` (the reconstruction registered to the scan) against the
dataset's ``gt_poses.csv``, and the similarity still left between them (its scale says how
far the registration's scale is off).

    .venv/bin/python bench/check_scan_alignment.py --results results/synthetic_photos
"""

from __future__ import annotations

import argparse
import json
import zlib  # noqa: F401  (before pycolmap: see descloc/__init__.py)
from pathlib import Path

import numpy as np
import pycolmap

from descloc.datasets.base import images_in, read_gt_poses, read_split
from descloc.paths import DatasetPaths
from descloc.utils.geometry import rotation_error_deg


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
    if failed:
        raise SystemExit(f"{d.dataset}: the alignment to the scan fails: {'; '.join(failed)}")


if __name__ == "__main__":
    main()
