"""Query localization plumbing: camera handling, failures recorded per query, poses.csv
columns; and the Descriptor-Matcher localizer on exact synthetic 2D-3D data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap
import pytest
from scipy import sparse
from scipy.spatial.transform import Rotation

from descloc.data import Camera
from descloc.errors import InputError
from descloc.localization.localizers import (
    DescriptorMatcherLocalizer,
    LocalizeOptions,
    candidates_per_feature,
    covisible_matches,
    localize_queries,
    pinhole_view,
    query_camera,
)
from descloc.localization.results import (
    OUTPUT_COLUMNS,
    QueryResult,
    merge_chunks,
    write_results,
)
from descloc.sfm.sift import Features2D
from descloc.utils.geometry import rotation_error_deg


def test_failures_are_rows_and_poses_csv_has_the_issue_columns(tmp_path: Path) -> None:
    cams = {"query/a.jpg": Camera(model="PINHOLE", width=64, height=48, params=(50, 50, 32, 24))}

    class Never:
        def warm_up(self) -> None:
            pass

        def localize(self, name, feats, camera):  # pragma: no cover - never reached
            raise AssertionError

    # the image does not exist: the error is recorded in the row, the loop goes on
    results = localize_queries(
        Never(), image_dir=tmp_path, names=["query/a.jpg", "query/b.jpg"], cameras=cams,
        model=None, options=LocalizeOptions(),
    )  # fmt: skip
    assert [r.registered for r in results] == [False, False]
    assert "No image at" in results[0].reason and "No intrinsics" in results[1].reason
    ok = QueryResult("query/c.jpg", True, np.eye(3), np.array([1.0, 2, 3]), 40, 100, 1.5,
                     timing={"forest": 0.25}, pairs_scored=1200)  # fmt: skip
    write_results(tmp_path / "chunks" / "0.csv", results[:1])
    write_results(tmp_path / "chunks" / "1.csv", [results[1], ok])
    df = merge_chunks(
        [tmp_path / "chunks" / "0.csv", tmp_path / "chunks" / "1.csv"],
        tmp_path / "poses.csv",
        tmp_path / "details.csv",
        frame_offset=np.zeros(3),
    )
    poses = pd.read_csv(tmp_path / "poses.csv")
    assert list(poses.columns) == OUTPUT_COLUMNS
    assert poses.image.tolist() == ["query/a.jpg", "query/b.jpg", "query/c.jpg"]
    assert poses.registered.tolist() == [False, False, True]
    assert poses.loc[2, ["qw", "tx", "ty", "tz"]].tolist() == [1.0, 1.0, 2.0, 3.0]
    assert poses.loc[0, ["qw", "tx"]].isna().all()
    assert "reason" in df.columns
    details = pd.read_csv(tmp_path / "details.csv").set_index("image")
    assert details.loc["query/c.jpg", ["seconds_forest", "pairs_scored"]].tolist() == [0.25, 1200]
    assert not [c for c in details.columns if c.startswith("seconds_pairs")]


def test_pinhole_view_undistorts() -> None:
    cam = pycolmap.Camera(model="SIMPLE_RADIAL", width=640, height=480, params=[500, 320, 240, 0.1])
    rays = np.array([[0.3, -0.2], [0.0, 0.0], [-0.4, 0.25]])
    px = cam.img_from_cam(np.c_[rays, np.ones(3)])
    und, K = pinhole_view(cam, px)
    np.testing.assert_allclose(und, (K @ np.c_[rays, np.ones(3)].T).T[:, :2], atol=1e-6)
    assert K[0, 0] == 500 and K[0, 2] == 320


def test_query_camera_prefers_cameras_csv_and_names_the_missing_one() -> None:
    cams = {"q.jpg": Camera(model="SIMPLE_PINHOLE", width=10, height=8, params=(9.0, 5.0, 4.0))}
    cam = query_camera("q.jpg", cams, None)
    assert cam.model.name == "SIMPLE_PINHOLE" and cam.width == 10
    with pytest.raises(InputError, match="other.jpg"):
        query_camera("other.jpg", cams, None)


class _OracleMatcher:
    """Stands in for the trained forest: shortlist = every keypoint, score 1 for the true
    partner (known from construction), small noise elsewhere. Tests the selection and pose
    plumbing, not learning (that is test_matcher's); it has no trees, so the tests turn the
    forest cascade (prefilter_trees) off."""

    def __init__(self, truth: np.ndarray, k: int) -> None:
        self.truth, self.k = truth, k
        self.visibility = sparse.csr_matrix(np.ones((k, 1)))  # one photo saw every keypoint

        class SL:
            def candidates(_self, d2, length=None):
                return np.broadcast_to(np.arange(k), (d2.shape[0], k))

        self.shortlist = SL()

    def score(self, desc3d, desc2d):
        # descriptors encode identity: desc3d[:,0] = keypoint id, desc2d[:,0] = partner id
        return np.where(desc3d[:, 0] == desc2d[:, 0].astype(np.float32), 0.9, 0.1).astype(
            np.float32
        )

    def warm_up(self):
        pass  # nothing to compile

    def score_candidates(self, desc3d, desc2d, cand, threads=2):
        flat = np.asarray(cand).reshape(-1)
        rows = np.repeat(np.asarray(desc2d), cand.shape[1], axis=0)
        return self.score(desc3d[flat], rows).reshape(cand.shape)


# a camera away from the origin, turned about every axis (cam_from_world)
R_TRUE = Rotation.from_euler("zyx", [35.0, -20.0, 12.0], degrees=True).as_matrix()
C_TRUE = np.array([2.5, -1.0, 4.0])
T_TRUE = -R_TRUE @ C_TRUE


def _world(points_cam: np.ndarray) -> np.ndarray:
    """Camera-frame points of the true camera in world coordinates."""
    return (points_cam - T_TRUE) @ R_TRUE


def test_descriptor_matcher_localizer_recovers_the_pose() -> None:
    """The estimate is cam_from_world: R and t of the true camera, whose centre is not the
    origin and whose rotation is not the identity (world_from_cam would fail here)."""
    rng = np.random.default_rng(0)
    k = 200
    pts_cam = np.c_[rng.uniform(-4, 4, (k, 2)), rng.uniform(6, 12, k)]
    cam = pycolmap.Camera(model="PINHOLE", width=640, height=480, params=[525, 525, 320, 240])
    uv = cam.img_from_cam(pts_cam) + rng.normal(0, 0.5, (k, 2))
    inside = (uv[:, 0] > 0) & (uv[:, 0] < 640) & (uv[:, 1] > 0) & (uv[:, 1] < 480)
    ids = np.flatnonzero(inside)
    desc3d = np.zeros((k, 32), np.float32)
    desc3d[:, 0] = np.arange(k)
    d2 = np.zeros((ids.size, 128), np.uint8)
    d2[:, 0] = ids % 256  # k <= 256: the id survives uint8
    feats = Features2D(uv[ids].astype(np.float32), np.ones(ids.size, np.float32), d2)
    pts3d = _world(pts_cam)
    loc = DescriptorMatcherLocalizer(
        _OracleMatcher(ids, k),
        pts3d,
        desc3d,
        LocalizeOptions(prefilter_trees=None, keypoint_positions="cloud"),
    )
    r = loc.localize("q", feats, cam)
    assert r.registered, r.reason
    assert r.inliers >= 0.9 * ids.size and r.matches == ids.size
    assert np.linalg.norm(-r.R.T @ r.t - C_TRUE) < 0.02
    assert rotation_error_deg(R_TRUE, r.R) < 0.1
    np.testing.assert_allclose(r.t, T_TRUE, atol=0.03)
    # the inlier matches it reports are the true 2D-3D pairs
    proj = cam.img_from_cam(r.inlier_points3D @ R_TRUE.T + T_TRUE)
    assert np.median(np.linalg.norm(proj - r.inlier_points2D, axis=1)) < 1.5


def test_max_per_keypoint_limits_features_per_3d_keypoint() -> None:
    """Each 3D point seen by two 2D features: one survives with max_per_keypoint 1, both
    with 2 (the selection keeps the best-scored first); the pose is the true one."""
    rng = np.random.default_rng(1)
    k = 120
    pts_cam = np.c_[rng.uniform(-3, 3, (k, 2)), rng.uniform(6, 10, k)]
    pts3d = _world(pts_cam)
    cam = pycolmap.Camera(model="PINHOLE", width=640, height=480, params=[525, 525, 320, 240])
    uv = cam.img_from_cam(pts_cam)
    ids = np.flatnonzero((uv[:, 0] > 1) & (uv[:, 0] < 639) & (uv[:, 1] > 1) & (uv[:, 1] < 479))
    twice = np.r_[ids, ids]
    desc3d = np.zeros((k, 32), np.float32)
    desc3d[:, 0] = np.arange(k)
    d2 = np.zeros((twice.size, 128), np.uint8)
    d2[:, 0] = twice
    pts2d = (uv[twice] + rng.normal(0, 0.3, (twice.size, 2))).astype(np.float32)
    feats = Features2D(pts2d, np.ones(twice.size, np.float32), d2)
    for limit, expected in ((1, ids.size), (2, twice.size)):
        opts = LocalizeOptions(
            max_per_keypoint=limit, prefilter_trees=None, keypoint_positions="cloud"
        )
        r = DescriptorMatcherLocalizer(_OracleMatcher(ids, k), pts3d, desc3d, opts).localize(
            "q", feats, cam
        )
        assert r.matches == expected and r.registered, (limit, r.reason)
        assert np.linalg.norm(-r.R.T @ r.t - C_TRUE) < 0.02
        assert rotation_error_deg(R_TRUE, r.R) < 0.1


def _visibility(rows: list[list[int]], photos: int) -> sparse.csr_matrix:
    """The 0/1 (keypoints, photos) matrix in which keypoint i was seen by the photos rows[i]."""
    r = np.repeat(np.arange(len(rows)), [len(x) for x in rows])
    c = np.concatenate([np.asarray(x, dtype=np.int64) for x in rows])
    return sparse.csr_matrix((np.ones(r.size), (r, c)), shape=(len(rows), photos))


def test_covisible_matches_split_each_vote_among_the_photos_that_saw_it() -> None:
    """60 matches to keypoints seen by photos 0 and 1, 180 to keypoints each seen by 3 of
    photos 2-9: counted whole, the wrong photos win (about 67 votes each against 60); split
    among the photos that saw the keypoint, photos 0 and 1 win (30 each against 22.5), so
    the two most-voted photos keep exactly the 60. A keypoint nobody saw is never kept."""
    rng = np.random.default_rng(4)
    wrong = [list(rng.choice(np.arange(2, 10), 3, replace=False)) for _ in range(180)]
    rows = [[0, 1]] * 60 + wrong
    rows.append([])
    vis = _visibility(rows, 10)
    kept = covisible_matches(vis, np.arange(241), 2)
    assert kept[:60].all() and not kept[60:].any()
    whole = np.asarray(vis.sum(axis=0)).ravel()
    assert set(np.argsort(-whole)[:2]) <= set(range(2, 10))  # counted whole: the wrong ones
    assert covisible_matches(vis, np.arange(241), 10)[:240].all()  # every photo: every seen one
    assert covisible_matches(vis, np.zeros(0, dtype=np.int64), 2).size == 0


def test_covisible_photos_leave_the_querys_own_matches_to_the_pose() -> None:
    """The localizer with localize.covisible_photos: of 60 right matches (keypoints photos 0
    and 1 saw) and 180 to scattered wrong keypoints (each seen by 3 of photos 2-9), only the
    60 reach P3P + MLESAC, and the pose is the true one; without it all 240 do."""
    rng = np.random.default_rng(5)
    n_right, n_wrong = 60, 180
    k = n_right + n_wrong
    pts_cam = np.c_[rng.uniform(-2.5, 2.5, (n_right, 2)), rng.uniform(6, 10, n_right)]
    cam = pycolmap.Camera(model="PINHOLE", width=640, height=480, params=[525, 525, 320, 240])
    uv_right = cam.img_from_cam(pts_cam)
    assert ((uv_right > 0) & (uv_right < [640, 480])).all()
    pts3d = np.r_[_world(pts_cam), rng.uniform(-50, 50, (n_wrong, 3))]
    uv = np.r_[uv_right, rng.uniform([0, 0], [640, 480], (n_wrong, 2))].astype(np.float32)
    desc3d = np.zeros((k, 32), np.float32)
    desc3d[:, 0] = np.arange(k)
    d2 = np.zeros((k, 128), np.uint8)
    d2[:, 0] = np.arange(k)  # every feature matched to "its" keypoint, right or wrong
    feats = Features2D(uv, np.ones(k, np.float32), d2)
    matcher = _OracleMatcher(np.arange(k), k)
    matcher.visibility = _visibility(
        [[0, 1]] * n_right
        + [list(rng.choice(np.arange(2, 10), 3, replace=False)) for _ in range(n_wrong)],
        10,
    )
    for photos, matches in ((2, n_right), (None, k)):
        opts = LocalizeOptions(
            covisible_photos=photos, prefilter_trees=None, keypoint_positions="cloud"
        )
        r = DescriptorMatcherLocalizer(matcher, pts3d, desc3d, opts).localize("q", feats, cam)
        assert r.matches == matches, photos
    opts = LocalizeOptions(covisible_photos=2, prefilter_trees=None, keypoint_positions="cloud")
    r = DescriptorMatcherLocalizer(matcher, pts3d, desc3d, opts).localize("q", feats, cam)
    assert r.registered and r.inliers == n_right, r.reason
    assert np.linalg.norm(-r.R.T @ r.t - C_TRUE) < 0.02
    assert rotation_error_deg(R_TRUE, r.R) < 0.1
    matcher.visibility = None
    with pytest.raises(ValueError, match="covisible_photos needs a matcher with visibility"):
        DescriptorMatcherLocalizer(matcher, pts3d, desc3d, opts).localize("q", feats, cam)


def test_the_shortlist_grows_with_the_map_only_where_a_share_is_set() -> None:
    """candidates_per_feature: the pair budget spread over the features, at least
    min_shortlist_share of the searched keypoints where set, never more than all of them."""
    o = LocalizeOptions(pair_budget=500_000)
    assert candidates_per_feature(o, 1400, 4650) == 357  # the default scene's queries
    assert candidates_per_feature(o, 1400, 60_000) == 357  # the same, however large the map
    assert candidates_per_feature(o, 1400, 200) == 200  # never more than the map has
    share = LocalizeOptions(pair_budget=500_000, min_shortlist_share=0.04)
    assert candidates_per_feature(share, 1400, 4650) == 357  # the budget's length is larger
    assert candidates_per_feature(share, 1400, 60_000) == 2400  # 4 % of the keypoints
    assert candidates_per_feature(LocalizeOptions(shortlist_length=50), 1400, 4650) == 50
    assert candidates_per_feature(LocalizeOptions(pair_budget=None), 1400, 4650) is None


def test_keypoint_positions_need_what_the_matcher_has() -> None:
    """triangulated and observations need a matcher with triangulated positions (and
    observations its observation shortlist's points): refused with what to do, not run on
    the cloud's points."""

    class Bare:
        positions = None
        shortlist = object()

    with pytest.raises(ValueError, match="keypoint_positions"):
        LocalizeOptions(keypoint_positions="mesh")
    for where in ("observations", "triangulated"):
        with pytest.raises(InputError, match="rerun train_pairs"):
            DescriptorMatcherLocalizer(Bare(), np.zeros((2, 3)), np.zeros((2, 32)),
                                       LocalizeOptions(keypoint_positions=where))  # fmt: skip
    Bare.positions = np.ones((2, 3))
    with pytest.raises(InputError, match="observation shortlist"):
        DescriptorMatcherLocalizer(Bare(), np.zeros((2, 3)), np.zeros((2, 32)), LocalizeOptions())
    opts = LocalizeOptions(keypoint_positions="triangulated")
    tri = DescriptorMatcherLocalizer(Bare(), np.zeros((2, 3)), np.zeros((2, 32)), opts)
    np.testing.assert_array_equal(tri.points3D, np.ones((2, 3)))
