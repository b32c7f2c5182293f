"""P3P minimal solvers: Lambda Twist (vectorised) and OpenCV's, on random exact problems."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from descloc.localization.p3p import p3p_lambdatwist, p3p_opencv

W, H, F = 640, 480, 525.0
K = np.array([[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]])


def random_p3p_problems(B: int, rng: np.random.Generator):
    R = Rotation.random(B, random_state=rng).as_matrix()
    t = rng.normal(0, 3, (B, 3))
    x_cam = np.concatenate([rng.uniform(-4, 4, (B, 3, 2)), rng.uniform(5, 20, (B, 3, 1))], -1)
    X = np.einsum("bji,bnj->bni", R, x_cam - t[:, None])  # R^T (x_cam - t)
    bearings = x_cam / np.linalg.norm(x_cam, axis=-1, keepdims=True)
    uv = (x_cam / x_cam[..., 2:]) @ K.T
    return R, t, X, bearings, uv[..., :2]


def closest_solution_error(R_sol, t_sol, R, t) -> np.ndarray:
    err = np.linalg.norm(R_sol - R[:, None], axis=(2, 3)) + np.linalg.norm(
        t_sol - t[:, None], axis=2
    )
    return np.nanmin(np.where(np.isfinite(err), err, np.inf), axis=1)


def test_lambdatwist_recovers_the_pose_among_its_solutions():
    rng = np.random.default_rng(1)
    R, t, X, bearings, uv = random_p3p_problems(300, rng)
    with np.errstate(all="ignore"):
        R_sol, t_sol = p3p_lambdatwist(bearings, X)
    assert R_sol.shape == (300, 4, 3, 3) and t_sol.shape == (300, 4, 3)
    assert np.all(closest_solution_error(R_sol, t_sol, R, t) < 1e-8)
    # every returned solution is a rotation that maps the 3 points onto their rays
    valid = np.isfinite(t_sol[..., 0])
    Rv = R_sol[valid]
    assert np.allclose(Rv.swapaxes(1, 2) @ Rv, np.eye(3), atol=1e-8)
    b, k = np.nonzero(valid)
    x_cam = np.einsum("sij,snj->sni", R_sol[b, k], X[b]) + t_sol[b, k][:, None]
    assert np.all(x_cam[..., 2] > 0)
    rays = x_cam / np.linalg.norm(x_cam, axis=-1, keepdims=True)
    assert np.allclose(rays, bearings[b], atol=1e-8)
    # OpenCV's solver finds the same true pose
    R_cv, t_cv = p3p_opencv(uv[:50], X[:50], K)
    assert np.all(closest_solution_error(R_cv, t_cv, R[:50], t[:50]) < 1e-6)


def test_lambdatwist_degenerate_samples_have_no_solution():
    rng = np.random.default_rng(2)
    _, _, X, bearings, _ = random_p3p_problems(2, rng)
    X[0, 2] = X[0, 0]  # repeated world point
    X[1, 2] = 0.5 * (X[1, 0] + X[1, 1])  # collinear world points
    with np.errstate(all="ignore"):
        _, t_sol = p3p_lambdatwist(bearings, X)
    assert not np.isfinite(t_sol).any()
