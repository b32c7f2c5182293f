"""Keypoint positions triangulated from their training observations (descloc.matching.positions):
photos with known, non-identity poses look at two sparse points near each keypoint; the
triangulation must land on the point most observations agree on, to the precision of the
pixels, also millions of metres from the origin, and keep the cloud's point where the
observations do not constrain it."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest

from descloc.matching.positions import Observations, TriangulationOptions, triangulate_keypoints
from descloc.utils.geometry import Pose

F, W, H = 800.0, 1024, 768
NOISE = 0.3  # pixels


def _look_at(centre: np.ndarray, target: np.ndarray) -> Pose:
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    return Pose.from_center(np.stack([x, np.cross(z, x), z]), centre)


def _rig(origin: np.ndarray, centres: np.ndarray) -> tuple[pycolmap.Reconstruction, list[str]]:
    """Photos at ``origin + centres`` looking at ``origin`` (a facade 10 m away)."""
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, "SIMPLE_RADIAL", F, W, H)
    cam.params = [F, W / 2, H / 2, -0.05]  # distortion: rays must come from cam_from_img
    rec.add_camera_with_trivial_rig(cam)
    names = []
    for k, c in enumerate(centres, start=1):
        pose = _look_at(origin + c, origin)
        q = pose.quat
        rot = pycolmap.Rotation3d(np.array([q[1], q[2], q[3], q[0]]))
        names.append(f"p{k:02d}.jpg")
        rec.add_image_with_trivial_frame(
            pycolmap.Image(name=names[-1], camera_id=1, image_id=k), pycolmap.Rigid3d(rot, pose.t)
        )
    return rec, names


def _observe(rec: pycolmap.Reconstruction, names: list[str], X: np.ndarray,
             rng: np.random.Generator, noise: float) -> np.ndarray:  # fmt: skip
    """(len(names), 2) pixels of X in every photo, with Gaussian noise."""
    by = {im.name: im for im in rec.images.values()}
    out = []
    for n in names:
        im = by[n]
        pose = im.cam_from_world()
        x = pose.rotation.matrix() @ X + pose.translation
        out.append(rec.cameras[im.camera_id].img_from_cam(x[None])[0])
    return np.asarray(out) + rng.normal(0.0, noise, (len(names), 2))


@pytest.mark.parametrize("far", [0.0, 3.5e6])
def test_the_position_most_observations_agree_on(far: float) -> None:
    rng = np.random.default_rng(4)
    origin = np.array([far, -far / 2, 120.0])
    centres = np.array([[x, -10.0, 1.0 + 0.3 * k] for k, x in enumerate(np.linspace(-3, 3, 8))])
    rec, names = _rig(origin, centres)
    # keypoint 0: 8 photos see sparse point a, 3 see point b, 4 cm beside it
    a = origin + np.array([0.2, 0.0, 0.5])
    b = a + np.array([0.04, 0.0, 0.0])
    # keypoint 1: seen by one photo only; keypoint 2: two photos 1 mm apart (no angle)
    c = origin + np.array([-0.5, 0.0, 0.2])
    d = origin + np.array([0.6, 0.0, -0.3])
    sparse = np.stack([a, b, c, d])
    obs_a = _observe(rec, names, a, rng, NOISE)
    obs_b = _observe(rec, names[:3], b, rng, 0.3)
    obs_c = _observe(rec, names[:1], c, rng, 0.3)
    rows = {"kp": [], "img": [], "xy": [], "row": []}
    for kp, row, xy, imgs in (
        (0, 0, obs_a, range(8)),
        (0, 1, obs_b, range(3)),
        (1, 2, obs_c, range(1)),
    ):
        for i, p in zip(imgs, xy, strict=True):
            rows["kp"].append(kp), rows["img"].append(i), rows["xy"].append(p)
            rows["row"].append(row)
    # two photos with centres 1 mm apart: a tiny ray angle
    tiny, tiny_names = _rig(origin, np.array([[0.0, -10.0, 1.0], [0.001, -10.0, 1.0]]))
    cloud = np.stack([a + [0.03, 0.0, 0.02], c + [0.02, 0.0, 0.0], d + [0.0, 0.0, 0.03]])
    obs = Observations(
        np.asarray(rows["kp"]), np.asarray(rows["img"]), np.asarray(rows["xy"]),
        np.asarray(rows["row"]), sparse, names,
    )  # fmt: skip
    xyz, ok, report = triangulate_keypoints(rec, obs, cloud, TriangulationOptions())
    assert ok.tolist() == [True, False, False]
    # 0.3 px of noise, 10 m away, photos over 6 m: about 6 mm in depth (100 / (800 * 6) * 0.3)
    assert np.linalg.norm(xyz[0] - a) < 0.015
    assert np.linalg.norm(xyz[0] - b) > 0.03
    np.testing.assert_array_equal(xyz[1:], cloud[1:])  # kept where not constrained
    assert report["triangulated"] == 1 and report["too_few_photos"] == 1
    assert report["moved_from_cloud"]["p50"] == pytest.approx(np.linalg.norm(xyz[0] - cloud[0]))

    obs_d = _observe(tiny, tiny_names, d, rng, 0.0)  # exact: only the angle is wrong
    tiny_obs = Observations(np.zeros(2, int), np.arange(2), obs_d, np.zeros(2, int), d[None],
                            tiny_names)  # fmt: skip
    xyz, ok, report = triangulate_keypoints(tiny, tiny_obs, cloud[2:], TriangulationOptions())
    assert not ok[0] and report["too_small_angle"] == 1
    np.testing.assert_array_equal(xyz[0], cloud[2])


def test_triangulation_options_are_checked() -> None:
    for bad in ({"max_error_px": 0.0}, {"min_angle_deg": -1.0}, {"min_photos": 1}):
        with pytest.raises(ValueError, match="triangulation"):
            TriangulationOptions(**bad)
