"""Similarity alignment of a model to ground truth from the train camera centres."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

from descloc.sfm.align import AlignOptions, align_to_ground_truth
from descloc.utils.geometry import Pose


def look_at(centre: np.ndarray, target: np.ndarray) -> Pose:
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Pose.from_center(np.stack([x, y, z]), centre)


def model_in_other_frame(
    gt: dict[str, Pose],
    s: float,
    R: np.ndarray,
    t: np.ndarray,
    *,
    noise: float,
    rng: np.random.Generator,
    corrupt: dict[str, np.ndarray] | None = None,
) -> pycolmap.Reconstruction:
    """A reconstruction whose cameras are the ground truth mapped by x -> (R^T (x - t)) / s."""
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, "PINHOLE", 500.0, 640, 480)
    rec.add_camera_with_trivial_rig(cam)
    for i, (name, pose) in enumerate(sorted(gt.items()), start=1):
        c_model = R.T @ (pose.center - t) / s + rng.normal(0, noise, 3)
        if corrupt and name in corrupt:
            c_model = c_model + corrupt[name]
        R_model = pose.R @ R  # world-to-camera rotation in the model frame
        cam_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(R_model), -R_model @ c_model)
        image = pycolmap.Image(name=name, camera_id=1, image_id=i)
        rec.add_image_with_trivial_frame(image, cam_from_world)
    return rec


@pytest.fixture()
def ground_truth() -> dict[str, Pose]:
    angles = np.linspace(0, np.pi, 20)
    return {
        f"{i:04d}.jpg": look_at(np.array([10 * np.cos(a), 10 * np.sin(a), 1.5]), np.zeros(3))
        for i, a in enumerate(angles)
    }


def test_recovers_similarity_and_ignores_outlier(ground_truth):
    rng = np.random.default_rng(0)
    s, R, t = (
        3.7,
        Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix(),
        np.array([100.0, -5.0, 2.0]),
    )
    names = sorted(ground_truth)
    train = set(names[1::2]) | {names[0]}
    bad = names[3]  # a train image wildly off
    rec = model_in_other_frame(
        ground_truth, s, R, t, noise=0.002, rng=rng, corrupt={bad: np.array([5.0, 0.0, 0.0])}
    )
    report = align_to_ground_truth(rec, ground_truth, train=train, options=AlignOptions())
    assert report["scale"] == pytest.approx(s, rel=1e-3)
    assert report["outliers"] == [bad]
    assert report["inliers"] == len(train) - 1
    for image in rec.images.values():
        if image.name == bad:
            continue
        np.testing.assert_allclose(
            image.projection_center(), ground_truth[image.name].center, atol=0.05
        )
        R_est = image.cam_from_world().rotation.matrix()
        np.testing.assert_allclose(R_est, ground_truth[image.name].R, atol=1e-3)
    assert report["query"]["count"] == len(names) - len(train)
    assert report["query"]["position_median"] < 0.05


def test_queries_do_not_enter_the_estimate(ground_truth):
    rng = np.random.default_rng(1)
    names = sorted(ground_truth)
    train = set(names[:10])
    # every query is shifted by 1 model unit (0.4 m) in the model: if queries entered the fit,
    # train errors would grow
    shift = {n: np.array([0.0, 0.0, 1.0]) for n in names[10:]}
    R = Rotation.from_euler("zyx", [-70, 15, 40], degrees=True).as_matrix()
    rec = model_in_other_frame(
        ground_truth, 0.4, R, np.array([3.0, 1.0, -2.0]), noise=0.0, rng=rng, corrupt=shift
    )
    report = align_to_ground_truth(rec, ground_truth, train=train, options=AlignOptions())
    assert report["scale"] == pytest.approx(0.4, rel=1e-9)
    assert report["train"]["position_max"] < 1e-6
    assert report["query"]["position_median"] == pytest.approx(0.4, abs=1e-6)


def test_too_few_train_images_is_a_clear_error(ground_truth):
    rng = np.random.default_rng(2)
    rec = model_in_other_frame(ground_truth, 1.0, np.eye(3), np.zeros(3), noise=0, rng=rng)
    with pytest.raises(ValueError, match="only 2 registered train images"):
        align_to_ground_truth(
            rec, ground_truth, train=set(sorted(ground_truth)[:2]), options=AlignOptions()
        )
