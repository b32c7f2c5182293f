"""Robust absolute pose from 2D-3D matches with very low inlier ratios (docs/method.md, step 9).

Pipeline of :func:`estimate_pose`:

1. **Minimal solver**: P3P (:mod:`descloc.localization.p3p`). A vectorised numpy port of
   Lambda Twist (Persson and Nordberg, ECCV 2018) solves a whole batch of samples at once on
   unit bearing vectors (K^-1 applied); every real solution (up to 4 per sample) is kept and
   scored, so no 4th point is needed to disambiguate. ``solver="opencv"`` loops over
   ``cv2.solveP3P`` instead (the same solutions); their speeds are compared in
   docs/performance.md.
2. **Scoring**: MLESAC (Torr and Zisserman 2000). With r_i the reprojection error in pixels,
   each match is explained by the mixture ``gamma * N2(0, sigma^2) + (1 - gamma) / v`` with
   ``v = width * height``; gamma is estimated per hypothesis by a few EM steps and the
   hypothesis with the lowest negative log-likelihood is kept. Residuals beyond the inlier
   threshold and points behind the camera have no inlier density (pure outliers), so only the
   few (hypothesis, match) pairs within the threshold enter the EM: the dense part of the cost
   is one projection of all matches per hypothesis.
3. **Sampling**: PROSAC (Chum and Matas 2005) over the matches ordered by the caller's
   ``scores`` (higher is better), uniform when there are none. Termination is PROSAC's: the
   fewest samples over all prefix lengths n of the ordering (only n = N when uniform) that give
   ``confidence`` of having drawn an all-inlier sample from the top n, given the best model's
   inlier ratio within them, among the prefixes whose inlier count is non-random (binomial
   test at 5% with the chance that a random match falls within the threshold) and already
   reaches ``min_inliers``. The sampling set itself keeps growing to all matches (as in
   COLMAP), so an early wrong best model cannot confine the search to a few top matches.
4. **Local optimisation**: each new best hypothesis is refined by Levenberg-Marquardt
   (``cv2.solvePnPRefineLM``) on its inliers and its inliers re-collected, a few rounds, kept
   when the likelihood improves (LO-RANSAC); this makes the inlier count, hence termination,
   reflect the pose rather than the three noisy points it came from.
5. **Verification**: a pose is registered only if it has at least ``min_inliers`` inliers
   (all in front of the camera by construction), they are at least ``min_inlier_ratio`` of the
   matches, and their convex hull (without the ``coverage_trim`` share farthest from their
   median: chance inliers) covers at least ``min_coverage`` of the image. The reasons
   for a rejection are returned; a rejected pose is never returned as the camera pose.

Inlier threshold: an absolute pixel value (``inlier_threshold_px``, default 12 px) that the
caller scales with the image: correct matches of this method lie 8-16 px from the projection
at 3072 px width (3D keypoints and SIFT keypoints are not the same physical point;
docs/method.md, Prototype measurements, where 8 px was clearly worse than 16 px), i.e. about
0.5% of the width, so use about 16-20 px there and proportionally less (not much under 4 px)
on 640 px images. The mixture's sigma defaults to half the threshold.

Pixel convention: COLMAP's (top-left pixel centre at (0.5, 0.5)); ``points2D`` and the
principal point of ``K`` must use the same one, which is all a pinhole projection needs.
Poses are world-to-camera, ``x_cam = R @ x_world + t`` (docs/conventions.md).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal, get_args

import cv2
import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.stats import binom

from descloc.localization.p3p import p3p_lambdatwist, p3p_opencv
from descloc.utils.geometry import Pose

logger = logging.getLogger(__name__)

SAMPLE_SIZE = 3  # P3P
NON_RANDOM_PSI = 0.05  # PROSAC non-randomness test: chance that a random model reaches I_n
SCORE_CHUNK_ELEMENTS = 32_768  # (pose, match) pairs projected at once: stays in cache
#: P3P solvers (descloc.localization.p3p): "lambdatwist" (vectorised numpy), "opencv" (cv2 loop)
Solver = Literal["lambdatwist", "opencv"]
SOLVERS: tuple[Solver, ...] = get_args(Solver)


@dataclass(kw_only=True)
class PoseOptions:
    """Options of :func:`estimate_pose`."""

    inlier_threshold_px: float = 12.0  # reprojection error (px) of an inlier; scale with width
    sigma_px: float | None = None  # inlier Gaussian std of the MLESAC mixture; None: thresh / 2
    confidence: float = 0.9999  # wanted chance of having drawn one all-inlier sample
    min_iterations: int = 100  # samples drawn at least (also the first adaptive bound)
    max_iterations: int = 100_000  # samples drawn at most
    batch_size: int = 256  # most samples solved and scored together (batches start at 16)
    em_iterations: int = 5  # EM steps estimating the mixing weight gamma of each hypothesis
    min_inliers: int = 12  # fewer inliers than this rejects the pose
    min_inlier_ratio: float = 0.03  # fewer inliers than this share of the matches rejects it
    min_coverage: float = 0.02  # inliers' convex-hull area / image area below this rejects it
    coverage_trim: float = 0.2  # share of inliers farthest from their median left out of hull
    refine: bool = True  # local optimisation of new best hypotheses and of the final pose
    refine_iterations: int = 5  # LM + re-collect-inliers rounds on the final pose
    # the final pose, after those rounds: COLMAP's refinement of its inliers (Levenberg-
    # Marquardt with a Cauchy loss of this scale in pixels, pycolmap.refine_absolute_pose),
    # its inliers then re-collected; None: none (the least squares of the rounds stand)
    final_loss_scale_px: float | None = None
    solver: Solver = "lambdatwist"  # P3P: "lambdatwist" (vectorised numpy) or "opencv" (cv2 loop)
    seed: int = 0  # numpy Generator seed; the result is a function of the inputs and this

    def __post_init__(self) -> None:
        """Check the ranges that would otherwise fail deep inside the estimator."""
        if not self.inlier_threshold_px > 0:
            raise ValueError(f"inlier_threshold_px must be > 0, got {self.inlier_threshold_px}")
        if self.sigma_px is not None and not self.sigma_px > 0:
            raise ValueError(f"sigma_px must be > 0 or None, got {self.sigma_px}")
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence must lie in (0, 1), got {self.confidence}")
        if self.min_iterations < 0 or self.max_iterations < 1:
            raise ValueError("min_iterations must be >= 0 and max_iterations >= 1")
        if self.batch_size < 1 or self.em_iterations < 1:
            raise ValueError("batch_size and em_iterations must be >= 1")
        if not 0 <= self.coverage_trim < 1:
            raise ValueError(f"coverage_trim must lie in [0, 1), got {self.coverage_trim}")
        if self.final_loss_scale_px is not None and not self.final_loss_scale_px > 0:
            raise ValueError(
                f"final_loss_scale_px must be > 0 or None, got {self.final_loss_scale_px}"
            )
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")

    @property
    def sigma(self) -> float:
        """The inlier standard deviation in pixels actually used."""
        return self.sigma_px if self.sigma_px is not None else self.inlier_threshold_px / 2.0


@dataclass
class PoseResult:
    """Outcome of :func:`estimate_pose`; the pose fields are None unless ``registered``."""

    registered: bool
    cam_from_world_R: np.ndarray | None  # (3, 3) world-to-camera rotation
    cam_from_world_t: np.ndarray | None  # (3,) world-to-camera translation
    inliers: np.ndarray  # (N,) bool mask over the matches (of the best pose, even if rejected)
    num_inliers: int
    iterations: int  # minimal samples drawn
    reason: str  # '' when registered, else why not ('; '-separated)
    num_matches: int = 0
    inlier_ratio: float = 0.0  # num_inliers / num_matches
    coverage: float = 0.0  # trimmed convex-hull area of the inlier keypoints / image area
    neg_log_likelihood: float = float("inf")  # MLESAC cost of the best pose (lower is better)
    gamma: float = 0.0  # EM mixing weight of the inlier Gaussian for the best pose
    median_error_px: float = float("nan")  # median reprojection error of the inliers
    termination_length: int = 0  # PROSAC prefix length n* that set the termination
    hypothesis_R: np.ndarray | None = None  # best pose found, registered or not (diagnostics)
    hypothesis_t: np.ndarray | None = None

    @property
    def pose(self) -> Pose | None:
        """The registered pose, or None."""
        if not self.registered or self.cam_from_world_R is None or self.cam_from_world_t is None:
            return None
        return Pose(self.cam_from_world_R, self.cam_from_world_t)


# ----------------------------------------------------------------------------- scoring


class _Scorer:
    """MLESAC scoring of many poses against all matches.

    The dense part (projecting every match under every pose) runs in float32 on world points
    centred at their mean, in chunks of hypotheses small enough to stay in cache; only the
    (pose, match) pairs within the threshold go on to the likelihood, in float64.
    """

    def __init__(
        self,
        uv: np.ndarray,
        X: np.ndarray,
        K: np.ndarray,
        threshold: float,
        sigma: float,
        area: float,
        em_iterations: int,
    ) -> None:
        self.uv, self.X, self.K = uv, X, K
        self.threshold, self.sigma, self.area = threshold, sigma, area
        self.em_iterations = em_iterations
        self.mu = X.mean(axis=0)
        self.Xc32 = np.ascontiguousarray((X - self.mu).T, dtype=np.float32)  # (3, N)
        self.u32 = uv[:, 0].astype(np.float32)
        self.v32 = uv[:, 1].astype(np.float32)
        self.chunk = max(1, SCORE_CHUNK_ELEMENTS // X.shape[0])

    def within(self, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pose, match) index pairs within the threshold and in front, with squared errors."""
        H, N = R.shape[0], self.X.shape[0]
        # x_cam = R (X - mu) + (t + R mu); P = K [R | t + R mu], one row block per pose
        tc = t + R @ self.mu
        P = np.concatenate([self.K @ R, (tc @ self.K.T)[:, :, None]], axis=2).astype(np.float32)
        thr2 = np.float32(self.threshold**2)
        out_h, out_i, out_r = [], [], []
        for s in range(0, H, self.chunk):
            Pc = P[s : s + self.chunk]
            h = Pc.shape[0]
            M = (Pc[:, :, :3].reshape(3 * h, 3) @ self.Xc32).reshape(h, 3, -1)
            M += Pc[:, :, 3:]
            a, b, w = M[:, 0], M[:, 1], M[:, 2]
            a -= self.u32 * w  # w * (projected u - observed u)
            b -= self.v32 * w
            a *= a
            b *= b
            a += b
            w2 = w * w
            m = a <= w2 * thr2
            m &= w > 0
            idx = np.flatnonzero(m)  # much faster than 2D nonzero
            hh, ii = np.divmod(idx, N)
            out_h.append(hh + s)
            out_i.append(ii)
            out_r.append(a[hh, ii].astype(np.float64) / w2.ravel()[idx])
        return np.concatenate(out_h), np.concatenate(out_i), np.concatenate(out_r)

    def score(self, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Negative log-likelihood, EM gamma and inlier count (each (H,)) of the poses."""
        H, N = R.shape[0], self.X.shape[0]
        hh, _, r2 = self.within(R, t)
        p_in = np.exp(-r2 / (2.0 * self.sigma**2)) / (2.0 * np.pi * self.sigma**2)
        p_out = 1.0 / self.area
        count = np.bincount(hh, minlength=H)
        gamma = np.full(H, 0.5)
        for _ in range(self.em_iterations):
            num = gamma[hh] * p_in
            z = num / (num + (1.0 - gamma[hh]) * p_out)
            gamma = np.bincount(hh, weights=z, minlength=H) / N
        gamma = np.clip(gamma, 0.0, 1.0 - 1e-12)
        mix = np.log(gamma[hh] * p_in + (1.0 - gamma[hh]) * p_out)
        nll = -np.bincount(hh, weights=mix, minlength=H) - (N - count) * np.log(
            (1.0 - gamma) * p_out
        )
        return nll, gamma, count

    def inliers(self, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inlier mask (N,) and reprojection errors (N,) of one pose, in float64."""
        x = self.X @ R.T + t
        z = x[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = x @ self.K.T
            err = np.linalg.norm(uvw[:, :2] / uvw[:, 2:3] - self.uv, axis=1)
            mask = (z > 0) & (err <= self.threshold)
        return mask, err


# ----------------------------------------------------------------------------- sampling


class _Prosac:
    """PROSAC sampling schedule over matches sorted by quality (Chum and Matas 2005)."""

    def __init__(self, num: int, max_iterations: int, progressive: bool) -> None:
        m = SAMPLE_SIZE
        self.num = num
        self.progressive = progressive
        n = np.arange(m, num + 1, dtype=np.float64)
        # T_n: expected number of samples drawn from U_n among max_iterations
        T = float(max_iterations) * np.ones_like(n)
        for i in range(m):
            T *= (n - i) / (num - i)
        # T'_n (n = m..N): the iteration at which the sampling set grows past n
        self.T_prime = np.concatenate([[1.0], 1.0 + np.cumsum(np.ceil(np.diff(T)))])

    def sample(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Indices (B, 3) into the quality order for the 1-based iterations ``t`` (B,)."""
        B, m = t.shape[0], SAMPLE_SIZE
        r = rng.random((B, m))
        if not self.progressive:
            size = np.full(B, self.num)
            uniform = np.ones(B, dtype=bool)
        else:
            # the set keeps growing to all N (as in COLMAP), not only to the termination length:
            # a wrong early best model must not confine the search to a few top matches
            size = m + np.searchsorted(self.T_prime[:-1], t, side="right")
            uniform = self.T_prime[size - m] < t
        # uniform rows: 3 distinct from the top `size`; others: u_size + 2 distinct from size-1
        pool = np.where(uniform, size, size - 1)
        i0 = np.where(uniform, np.floor(r[:, 0] * pool), size - 1).astype(np.int64)
        j1 = np.floor(r[:, 1] * np.where(uniform, pool - 1, pool)).astype(np.int64)
        j2 = np.floor(r[:, 2] * np.where(uniform, pool - 2, pool - 1)).astype(np.int64)
        # distinct values by shifting past those already drawn (in increasing order)
        i1 = np.where(uniform, j1 + (j1 >= i0), j1)
        lo = np.where(uniform, np.minimum(i0, i1), i1)
        hi = np.where(uniform, np.maximum(i0, i1), i1)
        i2 = j2 + (j2 >= lo)
        i2 = np.where(uniform, i2 + (i2 >= hi), i2)
        return np.stack([i0, i1, i2], axis=1)


def _required_iterations(
    inliers_sorted: np.ndarray,
    min_inliers_prefix: np.ndarray,
    confidence: float,
    progressive: bool,
) -> tuple[float, int]:
    """PROSAC's adaptive bound: (samples needed, termination length n*) for the best model.

    ``inliers_sorted`` is the best model's inlier mask in quality order; a prefix n < N can
    set the bound only if the model has at least ``min_inliers_prefix[n - 3]`` inliers in it;
    n = N (plain RANSAC's bound, the only one without scores) always can.
    """
    m = SAMPLE_SIZE
    N = inliers_sorted.shape[0]
    counts = np.cumsum(inliers_sorted)[m - 1 :]  # I_n for n = m..N
    n = np.arange(m, N + 1)
    ok = counts >= min_inliers_prefix
    ok[-1] = True
    if not progressive:
        counts, n, ok = counts[-1:], n[-1:], ok[-1:]
    eps = counts / n
    p_good = np.clip(eps[ok] ** m, 0.0, 1.0)  # chance that a sample from U_n is all inliers
    k = np.full(p_good.shape, np.inf)
    k[p_good >= 1.0] = 0.0
    mid = (p_good > 0.0) & (p_good < 1.0)
    k[mid] = np.log(1.0 - confidence) / np.log1p(-p_good[mid])
    best = int(np.argmin(k))
    return float(k[best]), int(n[ok][best])


# ----------------------------------------------------------------------------- estimator


def _coverage(points: np.ndarray, area: float, trim: float = 0.0) -> float:
    """Convex-hull area of 2D points as a share of ``area`` (0 when degenerate).

    The ``trim`` share of the points farthest from their median is left out first, so that a
    chance inlier or two far from a tight cluster of wrong ones does not inflate the hull.
    """
    if trim > 0 and points.shape[0] > 0:
        keep = points.shape[0] - int(np.floor(trim * points.shape[0]))
        dist = np.linalg.norm(points - np.median(points, axis=0), axis=1)
        points = points[np.argsort(dist, kind="stable")[:keep]]
    if points.shape[0] < 3:
        return 0.0
    try:
        return float(ConvexHull(points).volume) / area
    except QhullError:
        return 0.0


def _local_optimisation(
    scorer: _Scorer,
    R: np.ndarray,
    t: np.ndarray,
    nll: float,
    rounds: int,
) -> tuple[np.ndarray, np.ndarray, float]:
    """LM on the inliers, re-collect inliers, repeat; keep only likelihood improvements."""
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 1e-10)
    mask, _ = scorer.inliers(R, t)
    for _ in range(rounds):
        if mask.sum() < 6:
            break
        rvec = cv2.Rodrigues(R)[0]
        rvec, tvec = cv2.solvePnPRefineLM(
            scorer.X[mask],
            scorer.uv[mask],
            scorer.K,
            None,
            rvec,
            t.reshape(3, 1).copy(),
            criteria=criteria,
        )
        R_new = cv2.Rodrigues(rvec)[0]
        t_new = tvec.ravel()
        nll_new = float(scorer.score(R_new[None], t_new[None])[0][0])
        if not nll_new < nll - 1e-9:
            break
        R, t, nll = R_new, t_new, nll_new
        mask_new, _ = scorer.inliers(R, t)
        if np.array_equal(mask_new, mask):
            break
        mask = mask_new
    return R, t, nll


def _robust_refinement(
    scorer: _Scorer, R: np.ndarray, t: np.ndarray, scale: float, size: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP's absolute-pose refinement of the inliers of (R, t): Levenberg-Marquardt on
    the reprojection errors with a Cauchy loss of ``scale`` pixels, so that the inliers just
    within the threshold (a match to a neighbouring point) pull less than the precise ones.
    The pose is kept where it fails or leaves fewer than 6 inliers."""
    import pycolmap

    mask, _ = scorer.inliers(R, t)
    if mask.sum() < 6:
        return R, t
    K = scorer.K
    camera = pycolmap.Camera(
        model="PINHOLE",
        width=int(round(size[0])),
        height=int(round(size[1])),
        params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]],
    )
    options = pycolmap.AbsolutePoseRefinementOptions()
    options.loss_function_scale = float(scale)
    start = pycolmap.Rigid3d(pycolmap.Rotation3d(R), np.asarray(t, dtype=np.float64))
    out = pycolmap.refine_absolute_pose(
        start, scorer.uv.astype(np.float64), scorer.X.astype(np.float64), mask, camera, options
    )
    if out is None:
        return R, t
    pose = out["cam_from_world"]
    R_new, t_new = pose.rotation.matrix(), np.asarray(pose.translation, dtype=np.float64)
    if not (np.isfinite(R_new).all() and np.isfinite(t_new).all()):
        return R, t
    if scorer.inliers(R_new, t_new)[0].sum() < 6:
        return R, t
    return R_new, t_new


def _check_inputs(
    points2D: np.ndarray,
    points3D: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    scores: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    uv = np.asarray(points2D, dtype=np.float64).reshape(-1, 2)
    X = np.asarray(points3D, dtype=np.float64).reshape(-1, 3)
    K = np.asarray(K, dtype=np.float64)
    if uv.shape[0] != X.shape[0]:
        raise ValueError(f"{uv.shape[0]} points2D but {X.shape[0]} points3D")
    if K.shape != (3, 3) or K[2, 2] == 0 or np.any(K[2, :2] != 0):
        raise ValueError(f"K must be a 3x3 pinhole matrix with last row (0, 0, k), got {K}")
    K = K / K[2, 2]
    if not (np.isfinite(uv).all() and np.isfinite(X).all()):
        raise ValueError("points2D and points3D must be finite")
    if len(image_size) != 2 or min(image_size) <= 0:
        raise ValueError(f"image_size must be (width, height) > 0, got {image_size}")
    if scores is not None:
        scores = np.asarray(scores, dtype=np.float64).reshape(-1)
        if scores.shape[0] != uv.shape[0]:
            raise ValueError(f"{scores.shape[0]} scores for {uv.shape[0]} matches")
        scores = np.where(np.isfinite(scores), scores, -np.inf)
    return uv, X, K, scores


def _failure(num_matches: int, iterations: int, reason: str) -> PoseResult:
    """An unregistered result without any pose."""
    empty = np.zeros(num_matches, dtype=bool)
    return PoseResult(False, None, None, empty, 0, iterations, reason, num_matches=num_matches)


def estimate_pose(
    points2D: np.ndarray,
    points3D: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    *,
    scores: np.ndarray | None = None,
    options: PoseOptions,
) -> PoseResult:
    """Camera pose from 2D-3D matches by P3P in PROSAC-ordered LO-MLESAC, then verification.

    ``points2D`` (N, 2) undistorted pixels (COLMAP convention, like the principal point of
    ``K``), ``points3D`` (N, 3) world points, ``image_size`` (width, height) in pixels,
    ``scores`` (N,) optional match qualities (higher is better) that order the sampling.
    The pose is world-to-camera. A pose that fails verification is returned with
    ``registered=False``, ``cam_from_world_*`` None and the reasons in ``reason``.

    Long: one LO-MLESAC loop (PROSAC sampling, P3P, scoring, local optimisation, the
    stopping rule) whose state every step updates, then the verification; the steps that
    stand alone are the helpers above it.
    """
    uv, X, K, scores = _check_inputs(points2D, points3D, K, image_size, scores)
    N = uv.shape[0]
    if N < SAMPLE_SIZE + 1:
        return _failure(N, 0, f"too few matches: {N} (P3P needs at least {SAMPLE_SIZE + 1})")
    if N < options.min_inliers:
        return _failure(N, 0, f"too few matches: {N} < min_inliers {options.min_inliers}")

    width, height = float(image_size[0]), float(image_size[1])
    area = width * height
    scorer = _Scorer(
        uv, X, K, options.inlier_threshold_px, options.sigma, area, options.em_iterations
    )
    rng = np.random.default_rng(options.seed)
    progressive = scores is not None
    order = np.argsort(-scores, kind="stable") if scores is not None else np.arange(N)
    prosac = _Prosac(N, options.max_iterations, progressive)
    # non-randomness: a wrong model explains a random match with chance beta
    beta = min(1.0, np.pi * options.inlier_threshold_px**2 / area)
    n_all = np.arange(SAMPLE_SIZE, N + 1)
    min_random = binom.isf(NON_RANDOM_PSI, n_all - SAMPLE_SIZE, beta) + SAMPLE_SIZE + 1
    # a prefix ends the search only if the model already has the inliers registration needs
    min_prefix = np.maximum(min_random, max(options.min_inliers, SAMPLE_SIZE + 1))

    bearings = np.column_stack([uv, np.ones(N)]) @ np.linalg.inv(K).T
    bearings /= np.linalg.norm(bearings, axis=1, keepdims=True)

    best_nll = np.inf
    best_R = best_t = None
    required = float(options.min_iterations)
    n_star = N
    t_done = 0
    batch = 16
    max_batch = options.batch_size
    while t_done < options.max_iterations:
        limit = int(min(options.max_iterations, max(options.min_iterations, np.ceil(required))))
        if t_done >= limit:
            break
        B = min(batch, max_batch, limit - t_done)
        t_idx = np.arange(t_done + 1, t_done + B + 1)
        sample = order[prosac.sample(t_idx, rng)]  # (B, 3) match indices
        t_done += B
        batch *= 2
        with np.errstate(all="ignore"):
            if options.solver == "opencv":
                Rs, ts = p3p_opencv(uv[sample], X[sample], K)
            else:
                Rs, ts = p3p_lambdatwist(bearings[sample], X[sample])
        Rs, ts = Rs.reshape(-1, 3, 3), ts.reshape(-1, 3)
        valid = np.isfinite(ts).all(axis=1)
        if not valid.any():
            continue
        Rs, ts = Rs[valid], ts[valid]
        nll, _, _ = scorer.score(Rs, ts)
        h = int(np.argmin(nll))
        if not nll[h] < best_nll:
            continue
        R, t, cost = Rs[h], ts[h], float(nll[h])
        if options.refine:
            R, t, cost = _local_optimisation(scorer, R, t, cost, rounds=2)
        best_R, best_t, best_nll = R, t, cost
        mask, _ = scorer.inliers(R, t)
        required, n_star = _required_iterations(
            mask[order], min_prefix, options.confidence, progressive
        )
        logger.debug(
            "iteration %d: best nll %.2f, %d inliers, need %.0f iterations (n* = %d)",
            *(t_done, best_nll, int(mask.sum()), required, n_star),
        )

    if best_R is None or best_t is None:
        return _failure(N, t_done, "no P3P solution from any sample (degenerate matches?)")
    if options.refine:
        best_R, best_t, best_nll = _local_optimisation(
            scorer, best_R, best_t, best_nll, rounds=options.refine_iterations
        )
    if options.final_loss_scale_px is not None:
        best_R, best_t = _robust_refinement(
            scorer, best_R, best_t, options.final_loss_scale_px, (width, height)
        )
    nll, gamma, _ = scorer.score(best_R[None], best_t[None])
    best_nll, best_gamma = float(nll[0]), float(gamma[0])
    mask, errors = scorer.inliers(best_R, best_t)
    num_inliers = int(mask.sum())
    ratio = num_inliers / N
    coverage = _coverage(uv[mask], area, options.coverage_trim)

    reasons = []
    if num_inliers < options.min_inliers:
        reasons.append(f"too few inliers: {num_inliers} < min_inliers {options.min_inliers}")
    if ratio < options.min_inlier_ratio:
        reasons.append(
            f"inlier ratio {ratio:.4f} ({num_inliers}/{N}) < min_inlier_ratio "
            f"{options.min_inlier_ratio}"
        )
    if coverage < options.min_coverage:
        reasons.append(
            f"inliers cover {coverage:.4f} of the image < min_coverage {options.min_coverage}"
        )
    registered = not reasons
    return PoseResult(
        registered=registered,
        cam_from_world_R=best_R.copy() if registered else None,
        cam_from_world_t=best_t.copy() if registered else None,
        inliers=mask,
        num_inliers=num_inliers,
        iterations=t_done,
        reason="; ".join(reasons),
        num_matches=N,
        inlier_ratio=ratio,
        coverage=coverage,
        neg_log_likelihood=best_nll,
        gamma=best_gamma,
        median_error_px=float(np.median(errors[mask])) if num_inliers else float("nan"),
        termination_length=n_star,
        hypothesis_R=best_R.copy(),
        hypothesis_t=best_t.copy(),
    )
