"""Rule localization_figure: its rows built from the stage's files with the estimated pose,
with and without ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from descloc.errors import InputError
from descloc.evaluation.query_figure import render_points
from descloc.localization.results import QueryResult, write_inliers, write_results
from descloc.pointcloud.formats import PointCloud, write_ply
from descloc.steps import localization_figure
from descloc.utils.geometry import Pose


def test_figure_rows_use_the_estimated_pose_and_the_errors(tmp_path: Path) -> None:
    """From the stage's files: with the true pose as the estimate, the inlier 3D points
    project onto their 2D points, the render is the map seen from that pose, and the
    caption carries the query's errors from errors.csv in the dataset's unit; where the meta
    says there is no ground truth, errors.csv is not needed and no caption carries errors."""
    R = Rotation.from_euler("zyx", [25.0, -10.0, 5.0], degrees=True).as_matrix()
    pose = Pose.from_center(R, np.array([1.0, -0.5, -6.0]))
    cam = pycolmap.Camera(model="PINHOLE", width=64, height=48, params=[50, 50, 32, 24])
    rng = np.random.default_rng(1)
    pts_cam = np.c_[rng.uniform(-1, 1, (30, 2)), rng.uniform(4, 6, 30)]
    p3d = (pts_cam - pose.t) @ pose.R  # world points
    p2d = cam.img_from_cam(pts_cam)
    ds = tmp_path / "dataset"
    (ds / "images").mkdir(parents=True)
    Image.fromarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(ds / "images/q.png")
    pd.DataFrame(
        [{"image": "q.png", "model": "PINHOLE", "width": 64, "height": 48, "params": "50 50 32 24"}]
    ).to_csv(ds / "cameras.csv", index=False)
    (ds / "dataset.json").write_text(
        json.dumps({"name": "x", "units": "m", "files": {"cameras": True, "gt_poses": True}})
    )
    write_ply(tmp_path / "map.ply", PointCloud(p3d, np.full((30, 3), 200, np.uint8)))
    r = QueryResult("q.png", True, pose.R, pose.t, 30, 30, 0.1)
    r.inlier_points2D, r.inlier_points3D = p2d, p3d
    write_results(tmp_path / "poses.csv", [r])
    write_inliers(tmp_path / "inliers.npz", [r])
    pd.DataFrame(
        [
            {"method": "descriptor_matcher", "image": "q.png", "registered": True,
             "position_error_m": 0.0123, "rotation_error_deg": 0.45},
            {"method": "sfm_baseline", "image": "q.png", "registered": True,
             "position_error_m": 9.0, "rotation_error_deg": 9.0},
            {"method": "descriptor_matcher_refined", "image": "q.png", "registered": True,
             "position_error_m": 0.0045, "rotation_error_deg": 0.05},
        ]
    ).to_csv(tmp_path / "errors.csv", index=False)  # fmt: skip

    def draw(**refined: Path | None) -> dict:
        (item,) = localization_figure.main(
            {"dataset": "x", "max_queries": 3},
            cameras=ds / "cameras.csv",
            meta=ds / "dataset.json",
            images=ds / "images",
            model=tmp_path / "no_model",  # not read: the dataset has intrinsics
            map=tmp_path / "map.ply",
            poses=tmp_path / "poses.csv",
            inliers=[tmp_path / "inliers.npz"],
            figure=tmp_path / "localization.png",
            **{"errors": tmp_path / "errors.csv", **refined},
        )
        return item

    item = draw()
    np.testing.assert_allclose(item["projected"], p2d, atol=1e-3)  # float32 round trips
    np.testing.assert_allclose(item["points2D"], p2d, atol=1e-3)
    np.testing.assert_array_equal(
        item["render"], render_points(p3d, np.full((30, 3), 200, np.uint8), pose, cam)
    )
    assert (item["render"] == 200).all(axis=2).sum() >= 30  # the map is in view
    assert item["caption"].endswith("(error 0.0123 m, 0.45 deg)")
    assert (tmp_path / "localization.png").stat().st_size > 0
    assert "render_refined" not in item  # no refined poses given: two columns

    # the refined method's poses: a third column rendered from the refined pose
    moved = Pose.from_center(pose.R, pose.center + np.array([0.3, 0.0, 0.0]))
    write_results(tmp_path / "refined.csv", [QueryResult("q.png", True, moved.R, moved.t)])
    item = draw(refined=tmp_path / "refined.csv")
    want = render_points(p3d, np.full((30, 3), 200, np.uint8), moved, cam)
    np.testing.assert_array_equal(item["render_refined"], want)
    assert not np.array_equal(item["render_refined"], item["render"])
    assert item["caption_refined"].endswith("(error 0.0045 m, 0.05 deg)")
    write_results(tmp_path / "refined.csv", [QueryResult("q.png", False, reason="render check")])
    item = draw(refined=tmp_path / "refined.csv")
    assert "rejected" in item["caption_refined"] and (item["render_refined"] == 255).all()

    # a dataset without ground truth (its meta says so): no errors.csv, captions without errors
    with pytest.raises(InputError, match="has ground truth: give errors"):
        draw(errors=None)
    (ds / "dataset.json").write_text(
        json.dumps({"name": "x", "units": "m", "files": {"cameras": True, "gt_poses": False}})
    )
    item = draw(errors=None, refined=tmp_path / "refined.csv")
    assert item["caption"] == "map rendered from the estimated pose"
    assert "error" not in item["caption_refined"]
    item = draw(errors=tmp_path / "errors.csv")  # given anyway: not read, the meta decides
    assert item["caption"] == "map rendered from the estimated pose"
    np.testing.assert_allclose(item["projected"], p2d, atol=1e-3)
