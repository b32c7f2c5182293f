"""Rules top_view and cumulative_errors: with ground truth the top view draws the true
positions; without (the dataset's meta says so) its train cameras come from the SfM model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

from descloc.errors import InputError
from descloc.evaluation.error_plots import plot_top_view, sfm_poses
from descloc.localization.results import QueryResult, write_results
from descloc.pointcloud.formats import PointCloud, write_ply
from descloc.steps import cumulative_errors
from descloc.steps import top_view as step
from descloc.utils.geometry import Pose

METHODS = ["descriptor_matcher", "sfm_baseline"]


def _model(out: Path, poses: dict[str, Pose]) -> Path:
    """A COLMAP model holding ``poses`` (one pinhole camera, no points), written to ``out``."""
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, "PINHOLE", 50.0, 64, 48)
    rec.add_camera_with_trivial_rig(cam)
    for image_id, (name, pose) in enumerate(poses.items(), start=1):
        image = pycolmap.Image(name=name, camera_id=1, image_id=image_id)
        q = pose.quat
        rot = pycolmap.Rotation3d(np.array([q[1], q[2], q[3], q[0]]))  # x, y, z, w
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rot, pose.t))
    out.mkdir(parents=True)
    rec.write(str(out))
    return out


@pytest.fixture()
def files(tmp_path: Path) -> dict:
    rng = np.random.default_rng(0)
    R = Rotation.from_euler("x", 180, degrees=True).as_matrix()
    names = {"t1": "train", "t2": "train", "q1": "query", "q2": "query"}
    gt = {n: Pose.from_center(R, rng.normal(size=3) * 3) for n in names}
    pd.DataFrame({"image": list(names), "split": list(names.values())}).to_csv(
        tmp_path / "split.csv", index=False
    )
    pd.DataFrame([{"image": n, **p.as_row()} for n, p in gt.items()]).to_csv(
        tmp_path / "gt_poses.csv", index=False
    )
    write_ply(tmp_path / "map.ply", PointCloud(rng.normal(size=(500, 3)) * 5))
    poses = []
    for method in METHODS:
        p = gt["q1"]
        rows = [QueryResult("q1", True, p.R, p.t), QueryResult("q2", False, reason="x")]
        write_results(tmp_path / f"{method}.csv", rows)
        poses.append(tmp_path / f"{method}.csv")
    pd.DataFrame(
        {"method": [m for m in METHODS for _ in range(2)], "image": ["q1", "q2"] * 2,
         "registered": [True, False] * 2, "position_error_m": [0.0, np.nan] * 2,
         "rotation_error_deg": [0.0, np.nan] * 2}
    ).to_csv(tmp_path / "errors.csv", index=False)  # fmt: skip
    model = _model(tmp_path / "model", {n: gt[n] for n in ("t1", "t2", "q1")})
    return {"dir": tmp_path, "gt": gt, "poses": poses, "model": model}


def _meta(d: Path, with_gt: bool) -> Path:
    meta = {"name": "x", "units": "m", "files": {"cameras": True, "gt_poses": with_gt}}
    (d / "dataset.json").write_text(json.dumps(meta))
    return d / "dataset.json"


def test_top_view_with_and_without_ground_truth(
    files: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    d = files["dir"]
    drawn: list[tuple] = []  # the top views' (gt, train poses) as the step passes them

    def top_view(points, gt, est, out, **kwargs):
        drawn.append((gt, kwargs["train_poses"]))
        return plot_top_view(points, gt, est, out, **kwargs)

    monkeypatch.setattr(step, "plot_top_view", top_view)
    common = {"map": d / "map.ply", "poses": files["poses"], "split": d / "split.csv",
              "model": files["model"]}  # fmt: skip
    options = {"dataset": "x", "methods": METHODS}
    # with ground truth: the true positions, and the train cameras at their ground truth
    written = step.main(options, **common, meta=_meta(d, True), gt_poses=d / "gt_poses.csv",
                        top_view=d / "gt/top.png")  # fmt: skip
    assert written == d / "gt/top.png" and written.read_bytes()[:4] == b"\x89PNG"
    gt, train_poses = drawn[-1]
    assert sorted(gt) == sorted(files["gt"]) and train_poses is None  # train from the gt
    with pytest.raises(InputError, match="give gt_poses"):
        step.main(options, **common, meta=_meta(d, True), top_view=d / "gt/top2.png")

    # without: the ground truth is not read; the train cameras from the SfM model
    written = step.main(options, **common, meta=_meta(d, False), top_view=d / "own/top.png",
                        gt_poses=d / "absent.csv")  # fmt: skip
    assert written == d / "own/top.png" and written.read_bytes()[:4] == b"\x89PNG"
    gt, train_poses = drawn[-1]
    assert gt is None and sorted(train_poses) == ["q1", "t1", "t2"]  # the model's images


def test_cumulative_errors_plots_every_method(files: dict) -> None:
    d = files["dir"]
    out = cumulative_errors.main({"dataset": "x"}, errors=d / "errors.csv",
                                 meta=_meta(d, True), cumulative=d / "c/cum.png")  # fmt: skip
    assert out == d / "c/cum.png" and out.read_bytes()[:4] == b"\x89PNG"


def test_sfm_poses_reads_the_registered_images(files: dict) -> None:
    got = sfm_poses(files["model"])
    assert sorted(got) == ["q1", "t1", "t2"]
    for name, pose in got.items():
        np.testing.assert_allclose(pose.R, files["gt"][name].R, atol=1e-12)
        np.testing.assert_allclose(pose.t, files["gt"][name].t, atol=1e-12)
