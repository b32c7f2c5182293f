"""The map stage's point-cloud filters: median spacing, statistical outlier removal, the
removal of points no train image made."""

from __future__ import annotations

import numpy as np
import pytest
from fixtures.point_clouds import random_cloud

from descloc.pointcloud.filters import (
    keep_train_supported,
    median_spacing,
    statistical_outlier_removal,
)
from descloc.pointcloud.formats import PointCloud


def _grid(n: int, spacing: float) -> np.ndarray:
    ax = np.arange(n) * spacing
    xx, yy = np.meshgrid(ax, ax, indexing="ij")
    return np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])


def test_median_spacing_regular_grid() -> None:
    grid = _grid(40, 0.25)
    assert median_spacing(grid) == pytest.approx(0.25, abs=1e-12)
    # subsampled query points give the same answer, deterministically
    assert median_spacing(grid, sample=100, seed=3) == pytest.approx(0.25, abs=1e-12)
    assert median_spacing(grid, sample=100) == median_spacing(grid, sample=100)
    with pytest.raises(ValueError, match="at least 2"):
        median_spacing(np.zeros((1, 3)))


def test_sor_removes_planted_outliers_and_keeps_plane() -> None:
    rng = np.random.default_rng(1)
    plane = _grid(60, 0.05)
    plane[:, 2] = rng.normal(0.0, 0.002, len(plane))
    outliers = np.array(
        [[1.5, 1.5, 2.0], [-3.0, 0.5, 0.3], [0.2, 4.0, -1.0], [1.0, 1.0, -5.0], [5.0, 5.0, 5.0]]
    )
    points = np.vstack([plane, outliers])
    colors = np.zeros(points.shape, np.uint8)
    colors[len(plane) :] = 255
    cloud = PointCloud(points, colors)
    kept, keep = statistical_outlier_removal(cloud, nb_neighbors=20, std_ratio=2.0)
    assert keep.dtype == np.bool_ and keep.shape == (len(cloud),)
    assert not keep[len(plane) :].any()
    assert keep[: len(plane)].mean() > 0.98
    assert len(kept) == keep.sum()
    np.testing.assert_array_equal(kept.points, points[keep])
    assert kept.colors is not None and not kept.colors.any()
    with pytest.raises(ValueError, match="nb_neighbors"):
        statistical_outlier_removal(cloud, nb_neighbors=0)


def test_keep_train_supported() -> None:
    cloud = random_cloud(5)
    visibility = [
        ["train1.jpg", "query1.jpg"],
        ["query1.jpg"],
        ["query1.jpg", "query2.jpg"],
        ["train2.jpg"],
        [],
    ]
    kept, keep = keep_train_supported(cloud, visibility, {"train1.jpg", "train2.jpg"})
    np.testing.assert_array_equal(keep, [True, False, False, True, False])
    np.testing.assert_array_equal(kept.points, cloud.points[[0, 3]])
    with pytest.raises(ValueError, match="visibility"):
        keep_train_supported(cloud, visibility[:4], {"train1.jpg"})
