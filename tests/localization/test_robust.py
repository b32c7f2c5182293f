"""Robust absolute pose: PROSAC sampling, LO-MLESAC scoring, verification (P3P: test_p3p.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from descloc.localization.robust import (
    PoseOptions,
    PoseResult,
    _coverage,
    _Prosac,
    estimate_pose,
)
from descloc.utils.geometry import Pose, project, rotation_error_deg

W, H, F = 640, 480, 525.0
K = np.array([[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]])
GT = Pose.from_center(
    Rotation.from_euler("xyz", [5.0, -20.0, 3.0], degrees=True).as_matrix(), [1.0, 2.0, -3.0]
)


def backproject(pose: Pose, uv: np.ndarray, depth: np.ndarray, K: np.ndarray = K) -> np.ndarray:
    """World points seen at pixels ``uv`` (N, 2) with camera depths ``depth`` (N,)."""
    rays = np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(K).T
    return (rays * depth[:, None] - pose.t) @ pose.R


def scene(
    n: int,
    inlier_ratio: float,
    rng: np.random.Generator,
    *,
    noise: float = 2.5,
    score_separation: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """``n`` matches of which ``inlier_ratio`` are correct (noisy) observations of GT.

    Outliers pair a random scene point with a random pixel. With ``score_separation`` the
    scores are N(0, 1) plus that much for correct matches (informative but noisy).
    """
    n_in = int(round(n * inlier_ratio))
    uv = rng.uniform([0, 0], [W, H], (n, 2))
    X = backproject(GT, rng.uniform([0, 0], [W, H], (n, 2)), rng.uniform(5, 20, n))
    X[:n_in] = backproject(GT, uv[:n_in], rng.uniform(5, 20, n_in))
    uv[:n_in] += rng.normal(0, noise, (n_in, 2))
    correct = np.arange(n) < n_in
    scores = None
    if score_separation is not None:
        scores = rng.normal(0, 1, n) + score_separation * correct
    perm = rng.permutation(n)
    return uv[perm], X[perm], None if scores is None else scores[perm], correct[perm]


def pose_errors(result: PoseResult, gt: Pose = GT) -> tuple[float, float]:
    assert result.cam_from_world_R is not None and result.cam_from_world_t is not None
    est = Pose(result.cam_from_world_R, result.cam_from_world_t)
    return float(np.linalg.norm(est.center - gt.center)), rotation_error_deg(gt.R, est.R)


# ----------------------------------------------------------------------------- sampling


def test_prosac_draws_distinct_matches_from_a_growing_top_set():
    rng = np.random.default_rng(3)
    prosac = _Prosac(500, 10_000, progressive=True)
    t = np.arange(1, 5001)
    s = prosac.sample(t, rng)
    assert np.all((s[:, 0] != s[:, 1]) & (s[:, 0] != s[:, 2]) & (s[:, 1] != s[:, 2]))
    assert s.min() >= 0 and s.max() < 500
    # early samples come from the top ranks only, and the set grows to all matches
    assert s[:20].max() < 30
    assert np.all(np.diff([s[:k].max() for k in (100, 1000, 5000)]) >= 0)
    assert s.max() > 250
    uniform = _Prosac(500, 10_000, progressive=False).sample(t, rng)
    assert uniform[:20].max() > 100


# ----------------------------------------------------------------------------- estimator


def test_all_inliers_give_an_accurate_pose():
    uv, X, _, _ = scene(500, 1.0, np.random.default_rng(10))
    res = estimate_pose(uv, X, K, (W, H), options=PoseOptions(seed=0))
    assert res.registered, res.reason
    assert res.reason == ""
    assert res.num_inliers >= 495
    dc, dr = pose_errors(res)
    assert dc < 0.01 and dr < 0.1, (dc, dr)
    assert res.pose is not None and res.coverage > 0.5
    assert 2.0 < res.median_error_px < 4.0  # 2.5 px noise: median of a Rayleigh ~ 2.9 px


def test_ten_percent_inliers_informative_scores_need_far_fewer_iterations():
    uv, X, scores, correct = scene(1000, 0.10, np.random.default_rng(11), score_separation=1.0)
    with_scores = estimate_pose(uv, X, K, (W, H), scores=scores, options=PoseOptions(seed=1))
    uniform = estimate_pose(uv, X, K, (W, H), options=PoseOptions(seed=1))
    for res in (with_scores, uniform):
        assert res.registered, res.reason
        dc, dr = pose_errors(res)
        assert dc < 0.1 and dr < 0.5, (dc, dr)
        assert (res.inliers & correct).sum() >= 0.95 * correct.sum()
        assert (res.inliers & ~correct).sum() <= 10
        assert abs(res.gamma - 0.10) < 0.01  # EM's mixing weight: the inlier share
    # uniform sampling needs about log(1e-4) / log(1 - 0.1^3) = 9200 samples
    assert uniform.iterations > 5000
    assert with_scores.iterations * 10 < uniform.iterations, (
        with_scores.iterations,
        uniform.iterations,
    )


def test_five_percent_inliers_uninformative_scores_still_register():
    rng = np.random.default_rng(12)
    uv, X, _, correct = scene(400, 0.05, rng)
    scores = rng.random(400)  # unrelated to correctness
    res = estimate_pose(uv, X, K, (W, H), scores=scores, options=PoseOptions(seed=2))
    assert res.registered, res.reason
    dc, dr = pose_errors(res)
    assert dc < 0.1 and dr < 0.5, (dc, dr)
    assert (res.inliers & correct).sum() >= 18
    assert res.iterations <= PoseOptions().max_iterations


def test_pure_outliers_are_not_registered():
    uv, X, _, _ = scene(300, 0.0, np.random.default_rng(13))
    res = estimate_pose(uv, X, K, (W, H), options=PoseOptions(seed=3, max_iterations=20_000))
    assert not res.registered
    assert res.cam_from_world_R is None and res.cam_from_world_t is None and res.pose is None
    assert "too few inliers" in res.reason
    assert res.iterations == 20_000  # nothing good enough to stop early
    assert res.hypothesis_R is not None  # the rejected best pose stays for diagnostics


def planted_false_cluster(n_outliers: int, rng: np.random.Generator):
    """15 matches that agree with a wrong pose, all in a 40 px patch, plus random pairings."""
    wrong = Pose.from_center(
        Rotation.from_euler("xyz", [0.0, 25.0, 0.0], degrees=True).as_matrix() @ GT.R,
        GT.center + [30.0, 0.0, 10.0],
    )
    uv_c = rng.uniform([100, 100], [140, 140], (15, 2))
    X_c = backproject(wrong, uv_c, rng.uniform(5, 20, 15))
    uv_c += rng.normal(0, 1.0, (15, 2))
    uv_o, X_o, _, _ = scene(n_outliers, 0.0, rng)
    uv = np.vstack([uv_c, uv_o])
    X = np.vstack([X_c, X_o])
    # the planted matches look good to the matcher (repeated structure, say)
    scores = np.r_[rng.normal(2, 0.5, 15), rng.normal(0, 1, n_outliers)]
    return uv, X, scores, np.arange(len(uv)) < 15, wrong


def test_planted_false_cluster_is_rejected_by_verification():
    rng = np.random.default_rng(14)
    uv, X, scores, planted, wrong = planted_false_cluster(300, rng)
    res = estimate_pose(uv, X, K, (W, H), scores=scores, options=PoseOptions(seed=4))
    assert not res.registered and res.cam_from_world_R is None
    assert res.num_inliers >= 12  # the inlier count alone would have accepted it
    assert (res.inliers & planted).sum() >= 12
    assert "cover" in res.reason
    assert res.coverage < 0.01
    # the verification is what rejects it: without it the wrong pose is "registered"
    lax = PoseOptions(seed=4, min_coverage=0.0, min_inlier_ratio=0.0)
    accepted = estimate_pose(uv, X, K, (W, H), scores=scores, options=lax)
    assert accepted.registered
    assert pose_errors(accepted)[0] > 10.0  # tens of metres from the true pose
    # among 1000 outliers the inlier ratio (15/1015) fails too, whichever pose wins
    uv, X, scores, planted, _ = planted_false_cluster(1000, rng)
    opts = PoseOptions(seed=4, max_iterations=20_000)
    res = estimate_pose(uv, X, K, (W, H), scores=scores, options=opts)
    assert not res.registered and res.cam_from_world_R is None
    assert "inlier ratio" in res.reason


def test_coverage_ignores_a_few_far_inliers():
    rng = np.random.default_rng(21)
    cluster = rng.uniform([100, 100], [140, 140], (15, 2))
    far = np.array([[600.0, 450.0], [50.0, 400.0]])
    area = W * H
    assert _coverage(np.vstack([cluster, far]), area) > 0.05  # plain hull: inflated
    assert _coverage(np.vstack([cluster, far]), area, trim=0.2) < 0.005
    spread = rng.uniform([0, 0], [W, H], (20, 2))
    assert _coverage(spread, area, trim=0.2) > 0.3
    assert _coverage(spread[:2], area) == 0.0 and _coverage(np.zeros((5, 2)), area) == 0.0


@pytest.mark.parametrize("n", [0, 1, 3])
def test_fewer_than_four_matches(n):
    rng = np.random.default_rng(15)
    uv, X, _, _ = scene(n, 1.0, rng) if n else (np.zeros((0, 2)), np.zeros((0, 3)), None, None)
    res = estimate_pose(uv, X, K, (W, H), options=PoseOptions(min_inliers=0))
    assert not res.registered and res.cam_from_world_R is None
    assert "too few matches" in res.reason and res.iterations == 0
    assert res.inliers.shape == (n,) and not res.inliers.any()


def test_fewer_matches_than_min_inliers():
    uv, X, _, _ = scene(10, 1.0, np.random.default_rng(16))
    res = estimate_pose(uv, X, K, (W, H), options=PoseOptions())
    assert not res.registered and "min_inliers 12" in res.reason


@pytest.mark.parametrize("min_inliers", [12, 20])
def test_exactly_min_inliers_register_and_one_fewer_does_not(min_inliers):
    """A true pose with exactly ``min_inliers`` correct matches (1 px noise, spread over the
    image) among outliers registers; the same with one fewer is refused for that alone (its
    ratio and coverage pass)."""
    for k, registered in ((min_inliers, True), (min_inliers - 1, False)):
        rng = np.random.default_rng(22)
        n = 3 * min_inliers + 4  # at least min_inliers matches: the early exit does not decide
        uv = rng.uniform([0, 0], [W, H], (n, 2))
        X = backproject(GT, rng.uniform([0, 0], [W, H], (n, 2)), rng.uniform(5, 20, n))
        X[:k] = backproject(GT, uv[:k], rng.uniform(5, 20, k))
        uv[:k] += rng.normal(0, 1.0, (k, 2))
        options = PoseOptions(min_inliers=min_inliers, seed=0, max_iterations=3000)
        res = estimate_pose(uv, X, K, (W, H), options=options)
        assert res.num_inliers == k and res.inliers[:k].all()  # the true pose was found
        assert res.coverage > options.min_coverage and res.inlier_ratio > options.min_inlier_ratio
        assert res.registered is registered, res.reason
        if registered:
            assert pose_errors(res)[0] < 0.1
        else:
            assert res.reason == f"too few inliers: {k} < min_inliers {min_inliers}"


@pytest.mark.parametrize("refine", [True, False])
def test_deterministic_given_the_seed(refine):
    uv, X, _, _ = scene(300, 0.15, np.random.default_rng(17))
    a, b, c = (
        estimate_pose(uv, X, K, (W, H), options=PoseOptions(seed=seed, refine=refine))
        for seed in (7, 7, 8)
    )
    assert a.registered and a.iterations == b.iterations
    assert np.array_equal(a.inliers, b.inliers)
    assert np.array_equal(a.cam_from_world_R, b.cam_from_world_R)
    assert np.array_equal(a.cam_from_world_t, b.cam_from_world_t)
    assert a.neg_log_likelihood == b.neg_log_likelihood
    # the seed does drive the sampling (refinement brings both close to the same optimum)
    assert c.registered and not np.array_equal(a.cam_from_world_t, c.cam_from_world_t)


def test_points_behind_the_camera_are_outliers():
    rng = np.random.default_rng(18)
    uv, X, _, _ = scene(200, 1.0, rng)
    # mirror 100 points through the camera centre: same pixel, negative depth
    X_back = GT.center + (GT.center - X[:100])
    uv_back, depth = project(K, GT, X_back)
    assert np.all(depth < 0) and np.allclose(uv_back, project(K, GT, X[:100])[0])
    res = estimate_pose(
        np.vstack([uv, uv[:100]]), np.vstack([X, X_back]), K, (W, H), options=PoseOptions()
    )
    assert res.registered
    assert res.inliers[:200].sum() >= 195 and not res.inliers[200:].any()


def test_threshold_is_in_pixels_and_must_fit_the_match_offsets():
    """At 3072 px width correct matches are 8-16 px off: a 4 px threshold cannot register."""
    rng = np.random.default_rng(19)
    w, h, f = 3072, 2048, 2500.0
    K_big = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    n, n_in = 300, 90
    uv = rng.uniform([0, 0], [w, h], (n, 2))
    X = backproject(GT, rng.uniform([0, 0], [w, h], (n, 2)), rng.uniform(5, 20, n), K_big)
    X[:n_in] = backproject(GT, uv[:n_in], rng.uniform(5, 20, n_in), K_big)
    angle, radius = rng.uniform(0, 2 * np.pi, n_in), rng.uniform(8, 16, n_in)
    uv[:n_in] += radius[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    wide = estimate_pose(uv, X, K_big, (w, h), options=PoseOptions(inlier_threshold_px=20.0))
    assert wide.registered, wide.reason
    assert wide.num_inliers >= 85
    dc, dr = pose_errors(wide)
    assert dc < 0.1 and dr < 0.5, (dc, dr)
    narrow = estimate_pose(
        uv, X, K_big, (w, h), options=PoseOptions(inlier_threshold_px=4.0, max_iterations=5000)
    )
    assert not narrow.registered


def test_options_and_inputs_are_checked():
    assert PoseOptions(inlier_threshold_px=10.0).sigma == 5.0
    assert PoseOptions(sigma_px=3.0).sigma == 3.0
    with pytest.raises(ValueError, match="confidence"):
        PoseOptions(confidence=1.0)
    with pytest.raises(ValueError, match="solver"):
        PoseOptions(solver="epnp")
    uv, X, _, _ = scene(20, 1.0, np.random.default_rng(20))
    with pytest.raises(ValueError, match="points3D"):
        estimate_pose(uv, X[:-1], K, (W, H), options=PoseOptions())
    with pytest.raises(ValueError, match="scores"):
        estimate_pose(uv, X, K, (W, H), scores=np.ones(3), options=PoseOptions())
    with pytest.raises(TypeError):
        PoseOptions(12.0)  # type: ignore[misc]  # keyword-only


def test_the_final_cauchy_refinement_follows_the_precise_matches():
    """Most correct matches are precise (0.3 px), a third are offset by 2-3.5 px in one
    direction (a match to a neighbouring point, within the 4 px threshold): least squares
    is pulled by the offset ones, COLMAP's Cauchy refinement (final_loss_scale_px) much less;
    the pose and its inliers stay a registered, verified result."""
    rng = np.random.default_rng(7)
    n, n_off = 400, 130
    uv, X, _, correct = scene(n, 0.8, rng, noise=0.3)
    off = np.flatnonzero(correct)[:n_off]
    uv[off] += rng.uniform(2.0, 3.5, (n_off, 1)) * np.array([0.8, 0.6])  # one direction
    errs = {}
    for scale in (None, 0.5):
        options = PoseOptions(inlier_threshold_px=4.0, final_loss_scale_px=scale)
        r = estimate_pose(uv, X, K, (W, H), options=options)
        assert r.registered, r.reason
        errs[scale] = pose_errors(r)
    print(errs)
    # an offset in one direction turns the least-squares camera (measured: 0.11 deg, Cauchy
    # 0.02 deg); both centres stay within a few mm
    assert errs[0.5][1] < 0.5 * errs[None][1]
    assert errs[0.5][0] < 0.005
    with pytest.raises(ValueError, match="final_loss_scale_px"):
        PoseOptions(final_loss_scale_px=0.0)
