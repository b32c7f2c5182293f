"""The focal length estimated with the pose (``cli localize --estimate-focal``), on synthetic
queries whose focal length is withheld: 2D-3D matches of a known camera, most of them wrong,
ordered by a score that prefers the right ones (as the Descriptor-Matcher's are)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse
from scipy.spatial.transform import Rotation

from descloc.localization.robust import PoseOptions


def synthetic_query(seed: int, *, fov_deg: float, inlier_ratio: float, n: int = 800,
                    size: tuple[int, int] = (640, 480), noise_px: float = 1.0) -> dict:  # fmt: skip
    """Matches of a camera of ``fov_deg`` across the larger side: ``inlier_ratio`` of them
    right (pixel noise ``noise_px``), the others a wrong 3D point; scores higher (on average)
    for the right ones."""
    rng = np.random.default_rng(seed)
    w, h = size
    f = max(w, h) / 2 / np.tan(np.radians(fov_deg) / 2)
    R = Rotation.random(random_state=seed).as_matrix()
    C = rng.normal(size=3) * 5
    good = int(n * inlier_ratio)
    uv = rng.uniform([0, 0], [w, h], (n, 2))
    depth = rng.uniform(3, 15, n)
    X = (R.T @ (np.c_[(uv - [w / 2, h / 2]) / f, np.ones(n)] * depth[:, None]).T).T + C
    X[good:] = X[rng.integers(0, good, n - good)] + rng.normal(0, 2.0, (n - good, 3))
    uv[:good] += rng.normal(0, noise_px, (good, 2))
    scores = np.r_[rng.normal(1.0, 0.7, good), rng.normal(0.0, 0.7, n - good)]
    return {"uv": uv, "X": X, "f": f, "R": R, "C": C, "size": size, "scores": scores}


def errors(q: dict, R: np.ndarray, t: np.ndarray, f: float) -> tuple[float, float, float]:
    """Focal error (share), position error (scene units), rotation error (degrees)."""
    angle = np.degrees(np.arccos(np.clip((np.trace(R @ q["R"].T) - 1) / 2, -1, 1)))
    return abs(f - q["f"]) / q["f"], float(np.linalg.norm(-R.T @ t - q["C"])), float(angle)


def test_the_focal_length_is_found_with_the_pose() -> None:
    from descloc.localization.intrinsics import default_camera, estimate_focal_pose

    found = []
    for seed, fov in enumerate((35.0, 50.0, 65.0, 80.0, 100.0)):
        q = synthetic_query(seed, fov_deg=fov, inlier_ratio=0.1)
        guess = default_camera(*q["size"])  # COLMAP's 1.2 * max(w, h): 45 degrees
        res, camera = estimate_focal_pose(
            q["uv"], q["X"], guess, scores=q["scores"],
            options=PoseOptions(inlier_threshold_px=4.0, seed=0),
        )  # fmt: skip
        assert res.registered, res.reason
        found.append(errors(q, res.cam_from_world_R, res.cam_from_world_t, camera.params[0]))
    focal, position, rotation = np.median(found, axis=0)
    assert focal < 0.01 and position < 0.05 and rotation < 0.2, found


def test_no_pose_is_a_reason_not_a_camera() -> None:
    from descloc.localization.intrinsics import default_camera, estimate_focal_pose

    rng = np.random.default_rng(0)
    res, camera = estimate_focal_pose(
        rng.uniform(0, 640, (200, 2)), rng.uniform(-5, 5, (200, 3)), default_camera(640, 480),
        scores=None, options=PoseOptions(inlier_threshold_px=4.0, max_iterations=500),
    )  # fmt: skip
    assert not res.registered and camera is None and res.reason


@pytest.mark.parametrize("fov", [5.0, 170.0])
def test_a_focal_length_outside_the_bounds_is_not_registered(fov: float) -> None:
    from descloc.localization.intrinsics import FovBounds, default_camera, estimate_focal_pose

    q = synthetic_query(3, fov_deg=fov, inlier_ratio=0.3)
    res, camera = estimate_focal_pose(
        q["uv"], q["X"], default_camera(*q["size"]), scores=q["scores"],
        options=PoseOptions(inlier_threshold_px=4.0, seed=0), bounds=FovBounds(10.0, 150.0),
    )  # fmt: skip
    assert not res.registered and camera is None
    assert "outside 10-150 deg" in res.reason


class _Oracle:
    """A stand-in for the trained matcher: every 3D keypoint a candidate of every feature,
    scored 0.9 for the feature's true partner (desc[:, 0] holds the ids), else 0.1."""

    def __init__(self, k: int) -> None:
        self.shortlist = type("SL", (), {"candidates": lambda _, d2, length=None: np.broadcast_to(
            np.arange(k), (d2.shape[0], k))})()  # fmt: skip
        self.visibility = sparse.csr_matrix(np.ones((k, 1)))  # one photo saw every keypoint

    def warm_up(self) -> None:
        pass

    def score_candidates(self, desc3d, desc2d, cand, threads=2):
        rows = np.repeat(np.asarray(desc2d)[:, 0], cand.shape[1]).astype(np.float32)
        same = desc3d[np.asarray(cand).reshape(-1), 0] == rows
        return np.where(same, 0.9, 0.1).astype(np.float32).reshape(cand.shape)


def test_the_descriptor_matcher_estimates_the_focal_length_it_is_asked_to() -> None:
    import pycolmap

    from descloc.errors import InputError
    from descloc.localization.localizers import (
        DescriptorMatcherLocalizer,
        LocalizeOptions,
        localize_files,
    )
    from descloc.sfm.sift import Features2D

    rng = np.random.default_rng(0)
    k, f = 200, 525.0
    cam = pycolmap.Camera(model="SIMPLE_PINHOLE", width=640, height=480, params=[f, 320, 240])
    pts_cam = np.c_[rng.uniform(-4, 4, (k, 2)), rng.uniform(6, 12, k)]
    uv = cam.img_from_cam(pts_cam) + rng.normal(0, 0.5, (k, 2))
    ids = np.flatnonzero((uv[:, 0] > 0) & (uv[:, 0] < 640) & (uv[:, 1] > 0) & (uv[:, 1] < 480))
    desc3d = np.zeros((k, 32), np.float32)
    desc3d[:, 0] = np.arange(k)
    d2 = np.zeros((ids.size, 128), np.uint8)
    d2[:, 0] = ids
    feats = Features2D(uv[ids].astype(np.float32), np.ones(ids.size, np.float32), d2)
    options = LocalizeOptions(prefilter_trees=None, keypoint_positions="cloud")
    loc = DescriptorMatcherLocalizer(_Oracle(k), pts_cam, desc3d, options)
    guess = pycolmap.Camera(model="SIMPLE_PINHOLE", width=640, height=480, params=[768, 320, 240])
    r = loc.localize("q", feats, guess, estimate_focal=True)
    assert r.registered, r.reason
    assert loc.estimated_cameras["q"].params[0] == pytest.approx(f, rel=0.005)
    assert np.linalg.norm(-r.R.T @ r.t) < 0.02  # the world frame is the camera's
    assert "q" not in DescriptorMatcherLocalizer(_Oracle(k), pts_cam, desc3d,
                                                 loc.options).estimated_cameras  # fmt: skip
    with pytest.raises(InputError, match="descriptor_matcher only"):
        localize_files(object(), [], camera_of=dict().get, options=loc.options,  # type: ignore[arg-type]
                       estimate_focal={"q"})  # fmt: skip
