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


@pytest.mark.slow
def test_verification_rejects_a_wrong_pose_and_keeps_the_true_one(tmp_path) -> None:
    from scipy.spatial.transform import Rotation

    from descloc.datasets import get_reader
    from descloc.datasets.base import records_in
    from descloc.localization.render_match import RenderMatchOptions, refine_by_rendering
    from descloc.pointcloud.filters import median_spacing
    from descloc.pointcloud.formats import read_point_cloud
    from descloc.sfm.incremental import SparseOptions
    from descloc.sfm.sift import SiftExtractor
    from descloc.synthetic.scene import SceneOptions, generate_scene
    from descloc.utils.geometry import Pose

    root = generate_scene(tmp_path / "scene", SceneOptions(n_train=2, n_query=3))
    cloud = read_point_cloud(root / "scanner.ply")  # the scene's 1M-point coloured scan
    spacing = median_spacing(cloud.points)
    sift = SiftExtractor(SparseOptions(max_num_features=8192))
    rng = np.random.default_rng(0)
    options = RenderMatchOptions(max_rounds=1)
    for rec in records_in(get_reader("synthetic")(root).images, "query"):
        camera, gt = rec.camera.to_pycolmap(), rec.cam_from_world
        features = sift.extract(sift.read(rec.source))
        offset = rng.normal(size=3)
        wrong = Pose.from_center(
            Rotation.from_rotvec(np.radians(5.0) * offset / np.linalg.norm(offset)).as_matrix()
            @ gt.R,
            gt.center + 2.0 * offset / np.linalg.norm(offset),
        )
        for pose, should_pass in ((gt, True), (wrong, False)):
            res = refine_by_rendering(
                features, camera, pose, points3D=cloud.points, colors=cloud.colors,
                spacing=spacing, sift=sift, options=options,
            )  # fmt: skip
            assert res.registered == should_pass, (rec.name, should_pass, res.reason)
            if not should_pass:
                assert res.reason.startswith("render check") and res.cam_from_world is None
