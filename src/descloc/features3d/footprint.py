"""The footprint of a SIFT pixel: how long one pixel of the train photos' SIFT images is at the
depth where they see the scene, in map units. The 3D features' scales and radii are multiples
of it by default (``features3d.units: footprint``), so that a 3D keypoint describes the patch
of surface that a 2D SIFT feature of the same photos describes, whatever the dense map's
density (``dense.max_image_size``); the map's point spacing h stays where density is the point
(outlier removal, neighbourhoods of the map stage).

The footprint is the median, over every observation of a sparse point in a registered train
photo, of the point's depth divided by the focal length of the image that SIFT saw: the photo
downscaled to ``sparse.max_image_size`` (docs/method.md, step 5)."""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

import numpy as np
import pycolmap


def sift_scale(width: int, height: int, max_image_size: int) -> float:
    """The factor COLMAP's SIFT extraction resizes a ``width`` x ``height`` photo by."""
    return min(1.0, max_image_size / max(width, height))


def footprint(
    rec: pycolmap.Reconstruction, train: Collection[str], *, max_image_size: int
) -> tuple[float, dict[str, Any]]:
    """The median footprint (map units per SIFT pixel) of the train photos ``train`` of
    ``rec`` (a model in the map's frame), and a report (percentiles, counts)."""
    train = set(train)
    xyz = {pid: p.xyz for pid, p in rec.points3D.items()}
    parts, photos = [], 0
    for im in rec.images.values():
        if not im.has_pose or im.name not in train:
            continue
        ids = [p.point3D_id for p in im.points2D if p.has_point3D()]
        if not ids:
            continue
        cam = rec.cameras[im.camera_id]
        pose = im.cam_from_world()
        X = np.asarray([xyz[i] for i in ids], dtype=np.float64)
        depth = (X @ pose.rotation.matrix()[2]) + pose.translation[2]
        focal = float(np.mean([cam.focal_length_x, cam.focal_length_y]))
        focal *= sift_scale(cam.width, cam.height, max_image_size)
        parts.append(depth[depth > 0] / focal)
        photos += 1
    values = np.concatenate(parts) if parts else np.zeros(0)
    if values.size == 0 or not np.isfinite(values).all():
        raise ValueError(
            "features3d.units footprint: no train photo of the SfM model observes a sparse "
            "point in front of it"
        )
    median = float(np.median(values))
    report = {
        "median": median,
        "p10": float(np.percentile(values, 10)),
        "p90": float(np.percentile(values, 90)),
        "observations": int(values.size),
        "photos": photos,
        "sift_max_image_size": int(max_image_size),
    }
    return median, report


__all__ = ["footprint", "sift_scale"]
