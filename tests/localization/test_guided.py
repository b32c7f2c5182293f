"""Guided matching against indexed 3D points: a keypoint matches the observation of the
nearest descriptor among the points that project near it, Lowe's ratio is taken against
another point's observations only, each point keeps one keypoint, and points behind the
camera or far from every keypoint are never candidates."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from descloc.localization.guided import IndexedPoints, guided_point_matches
from descloc.utils.geometry import Pose


def _descriptor(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(5, 60, 128).astype(np.uint8)


def test_guided_point_matches_pick_the_near_distinctive_point() -> None:
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pose = Pose(Rotation.from_euler("xyz", [10, -20, 5], degrees=True).as_matrix(),
                np.array([0.3, -0.2, 4.0]))  # fmt: skip
    wanted_px = np.array([[100.0, 100.0], [300.0, 200.0], [500.0, 400.0], [50.0, 400.0]])

    def at(px: np.ndarray, depth: float) -> np.ndarray:  # the world point seen at px
        cam = np.c_[(px - K[:2, 2]) / K[0, 0], np.ones(len(px))] * depth
        return (cam - pose.t) @ pose.R

    a, b, c, d = (_descriptor(s) for s in range(4))
    points = np.vstack([
        at(wanted_px, 5.0),  # 0-3: one point under each keypoint
        at(wanted_px[[1]] + [2.0, 1.0], 5.2),  # 4: near keypoint 1, as like it as 1
        at(wanted_px[[0]] + [300.0, 0.0], 5.0),  # 5: keypoint 0's twin, far from it
        (pose.center + 2.0 * (pose.center - at(wanted_px[[2]], 5.0)[0]))[None],  # 6: behind
    ])  # fmt: skip
    point_of = np.array([0, 0, 1, 2, 3, 4, 5, 6])  # point 0 seen twice
    noisy = a.astype(int) + 3
    desc = np.vstack([a, noisy.clip(0, 255), b + 2, c, d, b - 2, a, c]).astype(np.float32)
    indexed = IndexedPoints(points, point_of, desc)
    query = np.vstack([a, b, c, d, d])
    query_px = np.vstack([wanted_px + 0.5, [[600.0, 30.0]]])  # the last: no point near it
    qi, pi, score = guided_point_matches(query_px, query, K, (640, 480), pose, indexed,
                                         radius=5.0, ratio=0.8)  # fmt: skip
    got = dict(zip(qi.tolist(), pi.tolist(), strict=True))
    # 0 -> 0 (its two observations are one point: no ratio against itself; the twin 5 is
    # 300 px away); 1 is ambiguous between points 1 and 4 (b + 2, b - 2): dropped; 2 -> 2
    # (the point behind the camera projecting near it is no candidate); 3 -> 3; 4: nothing
    assert got == {0: 0, 2: 2, 3: 3}
    assert np.all(score[qi == 0] == 1.0) and (score >= 0).all() and (score <= 1).all()
    # one keypoint per point: a second copy of keypoint 3 leaves one match to point 3
    qi, pi, _ = guided_point_matches(np.vstack([query_px[:4], query_px[3] + 1]),
                                     np.vstack([query[:4], d]), K, (640, 480), pose, indexed,
                                     radius=5.0, ratio=0.8)  # fmt: skip
    assert pi.tolist().count(3) == 1


def test_indexed_points_refuse_bad_rows() -> None:
    with pytest.raises(ValueError, match="descriptors for"):
        IndexedPoints(np.zeros((2, 3)), np.array([0, 1]), np.zeros((3, 128)))
    with pytest.raises(ValueError, match="outside"):
        IndexedPoints(np.zeros((2, 3)), np.array([0, 2]), np.zeros((2, 128)))
    with pytest.raises(ValueError, match="non-finite"):
        IndexedPoints(np.full((1, 3), np.nan), np.array([0]), np.zeros((1, 128)))
