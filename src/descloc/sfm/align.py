"""Bring a sparse model into the ground-truth frame by a similarity transform estimated from the
train camera centres only (LO-RANSAC over Umeyama fits: COLMAP's estimator via pycolmap)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pycolmap

from descloc.utils.geometry import Pose, rotation_error_deg

logger = logging.getLogger(__name__)


@dataclass(kw_only=True)
class AlignOptions:
    """Options of :func:`align_to_ground_truth`."""

    max_error: float | None = None  # RANSAC inlier distance in ground-truth units; None: relative
    max_error_rel: float = 0.02  # ... as a share of the train centres' bounding-box diagonal
    min_inliers: int = 3  # fewer inlier centres than this fails the alignment
    seed: int = 0


def _centres(
    rec: pycolmap.Reconstruction, gt: Mapping[str, Pose], names: set[str]
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Names, model centres (N, 3) and ground-truth centres (N, 3) of registered ``names``."""
    rows = []
    for image in rec.images.values():
        if image.name in names and image.name in gt and image.has_pose:
            rows.append((image.name, image.projection_center(), gt[image.name].center))
    rows.sort()
    if not rows:
        return [], np.zeros((0, 3)), np.zeros((0, 3))
    names_, src, tgt = zip(*rows, strict=True)
    return list(names_), np.array(src, dtype=float), np.array(tgt, dtype=float)


def align_to_ground_truth(
    rec: pycolmap.Reconstruction,
    gt: Mapping[str, Pose],
    *,
    train: set[str],
    options: AlignOptions,
) -> dict[str, Any]:
    """Transform ``rec`` in place into the ground-truth frame; return the alignment report.

    Only the train images' centres enter the estimate; the query images' errors after the
    transform are reported beside them (they are what the SfM poses of the queries are worth).

    Long: the robust similarity, its refit on the inliers, the transform applied and the
    report of train and query errors share the centres and the inlier set.
    """
    names, src, tgt = _centres(rec, gt, train)
    if len(names) < max(3, options.min_inliers):
        raise ValueError(
            f"alignment: only {len(names)} registered train images have ground truth; "
            f"need at least {max(3, options.min_inliers)}"
        )
    diag = float(np.linalg.norm(tgt.max(axis=0) - tgt.min(axis=0)))
    max_error = options.max_error if options.max_error is not None else options.max_error_rel * diag
    ransac = pycolmap.RANSACOptions()
    ransac.max_error = max_error
    ransac.random_seed = options.seed
    ransac.min_inlier_ratio = 0.2
    result = pycolmap.estimate_sim3d_robust(src, tgt, ransac)
    sim = None if result is None else result["tgt_from_src"]
    if sim is None:
        raise ValueError(
            f"alignment: no similarity transform found for {len(names)} train centres "
            f"(max error {max_error:.4g})"
        )
    residuals = np.linalg.norm(
        (src * sim.scale) @ sim.rotation.matrix().T + sim.translation - tgt, axis=1
    )
    inliers = residuals <= max_error
    if inliers.sum() < options.min_inliers:
        raise ValueError(
            f"alignment: only {int(inliers.sum())} of {len(names)} train centres within "
            f"{max_error:.4g} of ground truth"
        )
    rec.transform(sim)

    per_image = []
    for image in sorted(rec.images.values(), key=lambda im: im.name):
        if image.name not in gt or not image.has_pose:
            continue
        est = image.cam_from_world()
        pose = gt[image.name]
        per_image.append(
            {
                "image": image.name,
                "split": "train" if image.name in train else "query",
                "position_error": float(np.linalg.norm(image.projection_center() - pose.center)),
                "rotation_error_deg": rotation_error_deg(pose.R, est.rotation.matrix()),
            }
        )

    def stats(split: str) -> dict[str, float | int]:
        e = np.array([r["position_error"] for r in per_image if r["split"] == split])
        a = np.array([r["rotation_error_deg"] for r in per_image if r["split"] == split])
        if len(e) == 0:
            return {"count": 0}
        return {
            "count": int(len(e)),
            "position_median": float(np.median(e)),
            "position_max": float(e.max()),
            "rotation_median_deg": float(np.median(a)),
            "rotation_max_deg": float(a.max()),
        }

    report = {
        "scale": float(sim.scale),
        "rotation_wxyz": [float(v) for v in np.roll(sim.rotation.quat, 1)],
        "translation": [float(v) for v in sim.translation],
        "max_error": float(max_error),
        "train_centres_used": len(names),
        "inliers": int(inliers.sum()),
        "outliers": [n for n, ok in zip(names, inliers, strict=True) if not ok],
        "train": stats("train"),
        "query": stats("query"),
        "per_image": per_image,
    }
    logger.info(
        "alignment: scale %.6g, %d/%d train inliers, train centre error median %.4g, query %s",
        sim.scale,
        inliers.sum(),
        len(names),
        report["train"].get("position_median", float("nan")),
        report["query"].get("position_median", "n/a"),
    )
    return report
