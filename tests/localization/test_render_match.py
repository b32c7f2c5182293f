"""Render-and-match pieces: guided mutual matching with the ratio test, sub-pixel depth that
refuses depth edges, and the verification on the synthetic scene (a pose metres wrong is
rejected, the true pose passes)."""

from __future__ import annotations

import numpy as np
import pytest

from descloc.localization.render_match import depth_at, guided_matches
from descloc.sfm.sift import Features2D


def _features(points: list[tuple[float, float]], descriptors: list[list[int]]) -> Features2D:
    d = np.zeros((len(descriptors), 128), np.uint8)
    for i, row in enumerate(descriptors):
        d[i, : len(row)] = row
    return Features2D(np.asarray(points, np.float32), np.ones(len(points), np.float32), d)


def test_guided_matches_are_near_mutual_and_distinctive() -> None:
    query = _features([(10, 10), (50, 50), (90, 90), (130, 130)], [[100], [0, 100], [50], [7]])
    render = _features(
        [(12, 10), (200, 200), (51, 52), (52, 50), (91, 90), (92, 92), (131, 131)],
        [[100], [0, 100], [0, 91], [0, 90], [50], [52], [7]],
    )
    qi, ri, score = guided_matches(query, render, radius=5.0, ratio=0.8)
    got = dict(zip(qi.tolist(), ri.tolist(), strict=True))
    # 0 -> 0 (the exact twin at (200, 200) is outside the radius); 1 is ambiguous between two
    # near render keypoints at distances 9 and 10: the ratio test drops it; 2 -> 4 (distance
    # 0 against 2); 3 -> 6 (a single candidate passes)
    assert got == {0: 0, 2: 4, 3: 6}
    assert (score >= 0).all() and (score <= 1).all()
    # mutual: two query keypoints that both choose one render keypoint: only the nearer stays
    q2 = _features([(10, 10), (11, 10)], [[100], [90]])
    r2 = _features([(10, 11)], [[100]])
    qi, ri, _ = guided_matches(q2, r2, radius=5.0, ratio=0.8)
    assert qi.tolist() == [0] and ri.tolist() == [0]


def test_depth_at_is_bilinear_and_refuses_edges_and_holes() -> None:
    u, v = np.meshgrid(np.arange(20) + 0.5, np.arange(10) + 0.5)
    depth = 2.0 + 0.01 * u + 0.02 * v  # a smooth ramp sampled at pixel centres
    pts = np.array([[5.25, 4.75], [10.5, 3.5]])
    np.testing.assert_allclose(
        depth_at(depth, pts, 0.05), 2.0 + 0.01 * pts[:, 0] + 0.02 * pts[:, 1]
    )
    edge = depth.copy()
    edge[:, 11:] += 1.0  # a step between columns 10 and 11
    hole = depth.copy()
    hole[4, 5] = np.inf
    assert np.isnan(depth_at(edge, np.array([[11.2, 3.5]]), 0.05)).all()
    assert np.isfinite(depth_at(edge, np.array([[5.2, 3.5]]), 0.05)).all()
    assert np.isnan(depth_at(hole, np.array([[5.25, 4.75]]), 0.05)).all()
    assert np.isnan(depth_at(depth, np.array([[0.2, 0.2], [19.9, 5.0]]), 0.05)).all()  # border


def _first_round(monkeypatch, inliers: int, matches: int, fit: str = "render"):
    """One refinement round whose render gives ``matches`` lifted matches, of which the pose
    fit keeps ``inliers`` (rendering, SIFT and the estimator stubbed: a 160x120 camera); with
    ``fit`` sfm, then a guided fit to SfM points that finds no match."""
    import pycolmap

    from descloc.localization import render_match as rm
    from descloc.localization.robust import PoseResult
    from descloc.utils.geometry import Pose

    w, h = 160, 120
    camera = pycolmap.Camera(model="PINHOLE", width=w, height=h, params=[100.0, 100.0, 80, 60])
    grid = np.stack(np.meshgrid(np.linspace(20, 140, 20), np.linspace(20, 100, 10)), -1)
    points = grid.reshape(-1, 2)[:matches]
    feats = Features2D(points.astype(np.float32), np.ones(matches, np.float32),
                       np.zeros((matches, 128), np.uint8))  # fmt: skip
    every = np.arange(matches)
    start = Pose(np.eye(3), np.zeros(3))

    def estimate(uv, X, K, size, *, scores, options):
        if len(uv) == 0:  # the guided fit's: no match, no pose
            return PoseResult(registered=False, cam_from_world_R=None, cam_from_world_t=None,
                              inliers=np.zeros(0, bool), num_inliers=0, iterations=0,
                              reason="too few matches")  # fmt: skip
        mask = every < inliers
        return PoseResult(registered=True, cam_from_world_R=start.R, cam_from_world_t=start.t,
                          inliers=mask, num_inliers=inliers, iterations=1, reason="")  # fmt: skip

    monkeypatch.setattr(rm, "render_splats", lambda *a, **k: (np.zeros((h, w, 3), np.uint8),
                                                               np.full((h, w), 2.0)))  # fmt: skip
    monkeypatch.setattr(rm, "guided_matches", lambda *a, **k: (every, every, np.ones(matches)))
    monkeypatch.setattr(rm, "estimate_pose", estimate)
    from descloc.localization.guided import IndexedPoints

    indexed = IndexedPoints(np.zeros((1, 3)), np.zeros(1, np.int64), np.ones((1, 128)))
    matcher = rm.RenderMatcher(np.zeros((10, 3)), np.zeros((10, 3), np.uint8), 0.01,
                               rm.RenderMatchOptions(max_rounds=1, points=fit),
                               indexed=indexed)  # fmt: skip
    matcher._sift = lambda grey: feats
    empty = np.zeros(0, np.int64)
    monkeypatch.setattr(rm, "guided_point_matches", lambda *a, **k: (empty, empty, np.zeros(0)))
    return matcher.refine(np.zeros((h, w), np.uint8), camera, start, feats)


@pytest.mark.parametrize(
    ("inliers", "matches", "registered"),
    [
        (55, 200, False),  # above min_inliers (50), below the ratio: 27.5 % < 30 %
        (45, 100, False),  # above the ratio (45 %), below min_inliers
        (49, 150, False),  # one below min_inliers, at 33 %
        (50, 150, True),  # exactly min_inliers, above the ratio
        (60, 180, True),
    ],
)
def test_render_check_needs_both_min_inliers_and_the_ratio(
    monkeypatch, inliers, matches, registered
) -> None:
    """The verification of the first round refuses a pose that fails either bound on its
    own: a nearly right wrong pose with 40-60 inliers but a small share of its render
    matches, and one with a good share but too few inliers."""
    got = _first_round(monkeypatch, inliers, matches)
    assert got.first_inliers == inliers
    assert got.registered is registered, got.reason
    if registered:
        assert got.inliers == inliers and got.cam_from_world is not None
    else:
        assert got.cam_from_world is None
        assert got.reason == (
            f"render check: {inliers} inliers of {matches} render matches (at least 50 and "
            "30% needed)"
        )


def test_a_failed_fit_to_the_sfm_points_keeps_the_renders_pose(monkeypatch, caplog) -> None:
    """Where the guided fit to the SfM points finds no pose, the pose the render supports
    stands, with its inliers, and the job's log says so."""
    import logging

    with caplog.at_level(logging.WARNING, logger="descloc.localization.render_match"):
        got = _first_round(monkeypatch, 60, 180, fit="sfm")
    assert got.registered and got.inliers == 60 and got.cam_from_world is not None
    assert "guided fit failed; the pose stays the render's (60 inliers)" in caplog.text


@pytest.mark.slow
@pytest.mark.parametrize("points", ["render", "sfm"])
def test_refinement_on_the_synthetic_scene(scan_scene, scan_index, points) -> None:
    """On the synthetic scene's coloured 1M-point scan (spacing h about 1.8 cm): a pose 4 cm
    and 1 degree off is refined to within half the spacing and 0.1 degree (with the SfM
    points, a quarter of it: they are the train photos' keypoints, not the render's); a pose
    2 m and 5 degrees off is rejected by the verification, with the reason; the true pose
    passes."""
    from pycolmap import Bitmap
    from scipy.spatial.transform import Rotation

    from descloc.data import records_in
    from descloc.datasets import get_reader
    from descloc.localization.guided import IndexedPoints
    from descloc.localization.render_match import RenderMatcher, RenderMatchOptions, read_grey
    from descloc.localization.sfm_baseline import BaselineIndex
    from descloc.pointcloud.filters import median_spacing
    from descloc.pointcloud.formats import read_point_cloud
    from descloc.sfm.sift import SiftExtractor, SiftOptions
    from descloc.utils.geometry import Pose, rotation_error_deg

    root = scan_scene
    cloud = read_point_cloud(root / "scanner.ply")
    spacing = median_spacing(cloud.points)
    rng = np.random.default_rng(0)

    def perturbed(gt: Pose, metres: float, degrees: float) -> Pose:
        axis, offset = rng.normal(size=3), rng.normal(size=3)
        turn = Rotation.from_rotvec(np.radians(degrees) * axis / np.linalg.norm(axis))
        return Pose.from_center(
            turn.as_matrix() @ gt.R, gt.center + metres * offset / np.linalg.norm(offset)
        )

    index = BaselineIndex.load(scan_index)
    indexed = IndexedPoints(index.points3D, index.obs_point, index.descriptors())
    sift = SiftExtractor(SiftOptions(max_image_size=3200, max_num_features=8192, num_threads=2))

    def refine(image, camera, pose: Pose, rounds: int):
        options = RenderMatchOptions(max_rounds=rounds, points=points)
        photo = Bitmap.from_array(image)  # the photo's SIFT, as the Descriptor-Matcher's
        return RenderMatcher(cloud.points, cloud.colors, spacing, options, indexed=indexed).refine(
            image, camera, pose, sift.extract(photo)
        )

    for rec in records_in(get_reader("synthetic")(root).images, "query"):
        camera, gt = rec.camera.to_pycolmap(), rec.cam_from_world
        features = read_grey(rec.source)
        near = refine(features, camera, perturbed(gt, 0.04, 1.0), rounds=4)
        assert near.registered, (rec.name, near.reason)
        error = np.linalg.norm(near.cam_from_world.center - gt.center)
        assert error < (0.5 if points == "render" else 0.25) * spacing, (rec.name, error)
        assert rotation_error_deg(gt.R, near.cam_from_world.R) < 0.1
        far = refine(features, camera, perturbed(gt, 2.0, 5.0), rounds=1)
        assert not far.registered and far.cam_from_world is None
        assert far.reason.startswith("render check"), far.reason
        assert refine(features, camera, gt, rounds=1).registered


def test_schema_section_refine_is_render_match_options() -> None:
    """Every RenderMatchOptions field (but the estimator's) is a key of the config section
    ``refine`` with the same default, and refine_options builds the same options from it."""
    from dataclasses import fields
    from pathlib import Path

    import yaml

    from descloc.localization.render_match import RenderMatchOptions, refine_options

    repo = Path(__file__).resolve().parents[2]
    schema = yaml.safe_load((repo / "workflow/schemas/config.schema.yaml").read_text())
    props = schema["$defs"]["params"]["properties"]["refine"]["properties"]
    defaults = {k: v["default"] for k, v in props.items()}
    assert defaults.pop("enabled") is True
    ours = {f.name: getattr(RenderMatchOptions(), f.name) for f in fields(RenderMatchOptions)}
    ours.pop("pose")
    assert defaults == ours
    built = refine_options({"refine": {**defaults, "enabled": True, "max_rounds": 5}}, seed=7)
    assert built.max_rounds == 5 and built.pose.seed == 7
