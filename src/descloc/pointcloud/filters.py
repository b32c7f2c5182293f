"""Point-cloud filters of the map stage: the median point spacing, Open3D's statistical outlier
removal, and the removal of points that no train image made."""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from descloc.pointcloud.formats import PointCloud

log = logging.getLogger(__name__)


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    """Check and convert an (N, 3) coordinate array to float64."""
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {array.shape}")
    return array


def median_spacing(points: np.ndarray, *, sample: int = 100_000, seed: int = 0) -> float:
    """Median distance from a point to its nearest other point (deterministic subsample)."""
    points = _as_points(points, "points")
    n = len(points)
    if n < 2:
        raise ValueError(f"median spacing needs at least 2 points, got {n}")
    if sample < 1:
        raise ValueError(f"sample must be positive, got {sample}")
    tree = cKDTree(points)
    if n > sample:
        index = np.sort(np.random.default_rng(seed).choice(n, size=sample, replace=False))
        query = points[index]
    else:
        query = points
    dist, _ = tree.query(query, k=2)
    return float(np.median(dist[:, 1]))


def statistical_outlier_removal(
    cloud: PointCloud, *, nb_neighbors: int = 20, std_ratio: float = 2.0
) -> tuple[PointCloud, np.ndarray]:
    """Open3D statistical outlier removal; returns the kept cloud and the boolean keep mask."""
    import open3d as o3d

    if nb_neighbors < 1:
        raise ValueError(f"nb_neighbors must be at least 1, got {nb_neighbors}")
    if std_ratio <= 0:
        raise ValueError(f"std_ratio must be positive, got {std_ratio}")
    keep = np.zeros(len(cloud), dtype=bool)
    if len(cloud) == 0:
        return cloud.subset(keep), keep
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    _, kept_index = pcd.remove_statistical_outlier(
        nb_neighbors=int(nb_neighbors), std_ratio=float(std_ratio)
    )
    keep[np.asarray(kept_index, dtype=np.intp)] = True
    log.info(
        "statistical outlier removal (k=%d, std_ratio=%g): kept %d of %d points",
        nb_neighbors,
        std_ratio,
        int(keep.sum()),
        len(cloud),
    )
    return cloud.subset(keep), keep


def keep_train_supported(
    cloud: PointCloud, visibility: list[list[str]], train_images: set[str]
) -> tuple[PointCloud, np.ndarray]:
    """Keep the points made by at least one train image (drop those made only by query images)."""
    if len(visibility) != len(cloud):
        raise ValueError(
            f"visibility has {len(visibility)} entries but the cloud has {len(cloud)} points"
        )
    train = set(train_images)
    keep = np.fromiter(
        (not train.isdisjoint(images) for images in visibility), dtype=bool, count=len(cloud)
    )
    log.info(
        "kept %d of %d points supported by a train image (%d made only by other images)",
        int(keep.sum()),
        len(cloud),
        len(cloud) - int(keep.sum()),
    )
    return cloud.subset(keep), keep
