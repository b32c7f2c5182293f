"""The map stage: the points only query images made removed (through the files the dense stage
writes for a tiny synthetic scene), statistical outlier removal, scanner clouds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pycolmap
import pytest

from descloc.errors import InputError
from descloc.mvs.fusion import read_visibility
from descloc.pointcloud.formats import PointCloud, read_point_cloud, write_ply
from descloc.pointcloud.map_cloud import MapOptions, build_map, scanner_cloud


def test_map_drops_the_points_only_queries_made(tiny: dict, paper_run: dict, tmp_path: Path):
    """Through the files reconstruct_dense wrote: the points removed are exactly those whose
    images, read independently through the workspace model's image order (the .vis indices
    are positions in its registered images), are all outside the train set. Here the train
    set is every other train image, so that many points are made by the others alone."""
    out = paper_run["out"]
    fused = out / "fused.ply"
    train = set(sorted(tiny["train"])[::2])
    report = build_map(
        cloud_path=fused,
        vis_path=Path(f"{fused}.vis"),
        images_path=Path(f"{fused}.images.txt"),
        train=train,
        out=tmp_path / "map.ply",
        options=MapOptions(),
    )
    rec = pycolmap.Reconstruction(str(out / "workspace" / "sparse"))
    order = [rec.image(i).name for i in rec.reg_image_ids()]
    assert order != sorted(order)  # the ids are permuted: a name-ordered list would differ
    visibility = read_visibility(Path(f"{fused}.vis"))
    query_only = sum(all(order[int(k)] not in train for k in idx) for idx in visibility)
    by_name = sorted(order)  # what a reader that ignored the file's order would use
    wrong = sum(all(by_name[int(k)] not in train for k in idx) for idx in visibility)
    assert query_only > 0 and wrong != query_only  # the check below can fail
    assert report["query_only_removed"] == query_only
    assert report["points"] == len(read_point_cloud(tmp_path / "map.ply"))
    assert report["input_points"] == len(read_point_cloud(fused))
    with pytest.raises(InputError, match="only 0 points left"):
        build_map(
            cloud_path=fused,
            vis_path=Path(f"{fused}.vis"),
            images_path=Path(f"{fused}.images.txt"),
            train=set(),
            out=tmp_path / "empty.ply",
            options=MapOptions(),
        )
    assert not (tmp_path / "empty.ply").exists()


def plane_with_outliers(n: int = 60, outliers: int = 4) -> PointCloud:
    g = np.linspace(0.0, 1.0, n)
    xx, yy = np.meshgrid(g, g)
    pts = np.c_[xx.ravel(), yy.ravel(), np.zeros(n * n)]
    far = np.array([[0.5, 0.5, 5.0 + i] for i in range(outliers)])
    pts = np.vstack([pts, far])
    return PointCloud(pts, np.full((len(pts), 3), 128, np.uint8))


def _meta(path: Path, scanner: bool) -> Path:
    path.write_text(json.dumps({"name": "x", "files": {"scanner": scanner}}))
    return path


def test_scanner_cloud_becomes_the_map(tmp_path: Path) -> None:
    scanner = write_ply(tmp_path / "scanner.ply", plane_with_outliers())
    report = build_map(
        cloud_path=scanner_cloud(_meta(tmp_path / "dataset.json", True), scanner),
        out=tmp_path / "map.ply",
        options=MapOptions(),
    )
    assert "query_only_removed" not in report
    assert report["sor_removed"] == 4
    assert read_point_cloud(tmp_path / "map.ply").points[:, 2].max() < 1e-6
    assert report["median_spacing"] == pytest.approx(1 / 59, rel=1e-3)


def test_missing_scanner_is_a_clear_error(tmp_path: Path) -> None:
    """dataset.json decides, not the file: a scanner.ply the dataset says it lacks (the
    empty one ingestion writes, or a stale one) is refused."""
    scanner = write_ply(tmp_path / "scanner.ply", plane_with_outliers())
    with pytest.raises(InputError, match="has no scanner point cloud"):
        scanner_cloud(_meta(tmp_path / "dataset.json", False), scanner)
