"""The map stage: query-only points removed through fused.ply.vis, SOR, scanner clouds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from descloc.dense import MapOptions, build_map, scanner_cloud
from descloc.pointcloud import PointCloud, read_point_cloud, write_ply


def plane_with_outliers(n: int = 60, outliers: int = 4) -> PointCloud:
    g = np.linspace(0.0, 1.0, n)
    xx, yy = np.meshgrid(g, g)
    pts = np.c_[xx.ravel(), yy.ravel(), np.zeros(n * n)]
    far = np.array([[0.5, 0.5, 5.0 + i] for i in range(outliers)])
    pts = np.vstack([pts, far])
    return PointCloud(pts, np.full((len(pts), 3), 128, np.uint8))


def write_vis(path: Path, per_point: list[list[int]]) -> None:
    words = [np.array([len(per_point)], "<u8").tobytes()]
    for idx in per_point:
        words.append(np.array([len(idx), *idx], "<u4").tobytes())
    path.write_bytes(b"".join(words))


def test_fused_cloud_loses_query_only_points_and_outliers(tmp_path: Path) -> None:
    cloud = plane_with_outliers()
    fused = write_ply(tmp_path / "fused.ply", cloud)
    n = len(cloud)
    # image 0 and 1 are train, 2 is a query: every 10th point was made by the query alone
    per_point = [[2] if i % 10 == 0 else ([0, 2] if i % 3 else [1]) for i in range(n)]
    write_vis(Path(f"{fused}.vis"), per_point)
    Path(f"{fused}.images.txt").write_text("t0.jpg\nt1.jpg\nq0.jpg\n")
    report = build_map(
        cloud_path=fused, out=tmp_path / "map.ply", options=MapOptions(), train={"t0.jpg", "t1.jpg"}
    )
    expected_query_only = sum(1 for i in range(n) if i % 10 == 0)
    assert report["query_only_removed"] == expected_query_only
    out = read_point_cloud(tmp_path / "map.ply")
    assert report["points"] == len(out)
    assert out.points[:, 2].max() < 1e-6  # the far outliers are gone
    assert len(out) >= 0.95 * (n - expected_query_only - 4)
    assert report["median_spacing"] == pytest.approx(1 / 59, rel=1e-3)


def test_scanner_cloud_becomes_the_map(tmp_path: Path) -> None:
    ds = tmp_path / "dataset"
    ds.mkdir()
    write_ply(ds / "scanner.ply", plane_with_outliers())
    (ds / "dataset.json").write_text(json.dumps({"name": "x", "files": {"scanner": True}}))
    report = build_map(
        cloud_path=scanner_cloud(ds / "dataset.json"),
        out=tmp_path / "map.ply",
        options=MapOptions(),
    )
    assert "query_only_removed" not in report
    assert report["sor_removed"] >= 4


def test_missing_scanner_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "dataset.json").write_text(json.dumps({"name": "x", "files": {"scanner": False}}))
    with pytest.raises(FileNotFoundError, match="has no scanner point cloud"):
        scanner_cloud(tmp_path / "dataset.json")


def test_empty_after_filter_is_a_clear_error(tmp_path: Path) -> None:
    cloud = plane_with_outliers(n=10)
    fused = write_ply(tmp_path / "fused.ply", cloud)
    write_vis(Path(f"{fused}.vis"), [[0]] * len(cloud))
    Path(f"{fused}.images.txt").write_text("q0.jpg\n")
    with pytest.raises(ValueError, match="only 0 points left"):
        build_map(cloud_path=fused, out=tmp_path / "map.ply", options=MapOptions(), train=set())
