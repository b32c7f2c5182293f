"""Check: where the 3D keypoint of each positive training pair lands in its train image under
the GROUND-TRUTH pose, against the pair's 2D keypoint (issue 4: >= 90 % within 6 px on the
synthetic scene). Prints the distribution.

    .venv/bin/python bench/check_pairs.py --dataset synthetic
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from descloc.data import read_cameras, read_gt_poses
from descloc.features3d.features import read_features3d
from descloc.matching.train_pairs import read_pairs

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="synthetic")
    ap.add_argument("--bound", type=float, default=6.0, help="pixels")
    args = ap.parse_args()
    res = REPO / "results" / args.dataset
    report = json.loads((res / "train/pairs.json").read_text())
    pairs = read_pairs(res / "train/pairs.npz")
    kp = read_features3d(Path(report["features3d"])).points3D.astype(np.float64)
    gt = read_gt_poses(res / "dataset" / "gt_poses.csv")
    cams = read_cameras(res / "dataset" / "cameras.csv")
    names = pairs["image_names"]
    pos = np.flatnonzero(pairs["label"] == 1)
    err = np.full(pos.size, np.inf)
    for i, name in enumerate(names):
        sel = np.flatnonzero(pairs["image_index"][pos] == i)
        c, pose = cams[name], gt[name]
        cam = c.to_pycolmap()
        x = (pose.R @ kp[pairs["kp_index"][pos[sel]]].T).T + pose.t
        front = x[:, 2] > 0
        uv = np.full((sel.size, 2), np.nan)
        uv[front] = cam.img_from_cam(x[front])
        e = np.linalg.norm(uv - pairs["points2D"][pos[sel]], axis=1)
        err[sel] = np.where(np.isfinite(e), e, np.inf)
    q = {p: float(np.percentile(err, p)) for p in (10, 25, 50, 75, 90, 95, 99)}
    within = float(np.mean(err <= args.bound))
    print(
        f"{args.dataset}: {pos.size} positives; reprojection with ground-truth poses (px): "
        + ", ".join(f"p{k} {v:.2f}" for k, v in q.items())
    )
    print(
        f"  within {args.bound:g} px: {100 * within:.1f} %  (alpha {report['alpha']:.4g}, "
        f"h {report['spacing']:.4g})"
    )


if __name__ == "__main__":
    main()
