"""P3P minimal solvers for :func:`descloc.localization.robust.estimate_pose`.

Both solve a batch of 3-point samples and return every real solution (up to 4 per sample)
in one layout, ``R`` (B, 4, 3, 3) and ``t`` (B, 4, 3), invalid solutions NaN, so the
estimator scores all of them and needs no 4th point to disambiguate:

- :func:`p3p_lambdatwist`: a vectorised numpy port of Lambda Twist (Persson and Nordberg,
  ECCV 2018) on unit bearing vectors (K^-1 applied), the whole batch at once;
- :func:`p3p_opencv`: a loop over ``cv2.solveP3P`` on pixels (the same solutions).

Their speeds are compared in docs/performance.md. Poses are world-to-camera,
``lambda * bearing = R @ X + t`` (docs/conventions.md).
"""

from __future__ import annotations

import cv2
import numpy as np


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (faster than np.cross for small batches)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (..., 3) arrays."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def p3p_lambdatwist(bearings: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised Lambda Twist P3P over a batch.

    ``bearings`` (B, 3, 3): unit viewing rays of the three points in each sample (rows);
    ``X`` (B, 3, 3): their world points. Returns ``R`` (B, 4, 3, 3) and ``t`` (B, 4, 3) with
    ``lambda * bearing = R @ X + t`` (lambda > 0); invalid solutions are NaN.

    Long: Persson and Nordberg's solver (ECCV 2018) written out in their order and
    vectorised over the batch; its steps pass a dozen (B, ...) arrays on, which split
    functions would only hand back and forth.
    """
    y0, y1, y2 = bearings[:, 0], bearings[:, 1], bearings[:, 2]
    dX12, dX13, dX23 = X[:, 0] - X[:, 1], X[:, 0] - X[:, 2], X[:, 1] - X[:, 2]
    a12, a13, a23 = _dot(dX12, dX12), _dot(dX13, dX13), _dot(dX23, dX23)
    b12, b13, b23 = _dot(y0, y1), _dot(y0, y2), _dot(y1, y2)
    B = bearings.shape[0]
    zero = np.zeros(B)
    # the two conics; p(g) = det(D1 + g D2) is degenerate at a real root g
    D1 = np.stack(
        [
            np.stack([a23, -a23 * b12, zero], -1),
            np.stack([-a23 * b12, a23 - a12, a12 * b23], -1),
            np.stack([zero, a12 * b23, -a12], -1),
        ],
        -1,
    )  # columns in the last axis: D1[:, i, j] = column j, row i
    D2 = np.stack(
        [
            np.stack([a23, zero, -a23 * b13], -1),
            np.stack([zero, -a13, a13 * b23], -1),
            np.stack([-a23 * b13, a13 * b23, a23 - a13], -1),
        ],
        -1,
    )
    c1_, c2_ = D1.transpose(0, 2, 1), D2.transpose(0, 2, 1)  # (B, col, row)
    adj1 = np.stack(
        [_cross(c1_[:, 1], c1_[:, 2]), _cross(c1_[:, 2], c1_[:, 0]), _cross(c1_[:, 0], c1_[:, 1])],
        1,
    )
    adj2 = np.stack(
        [_cross(c2_[:, 1], c2_[:, 2]), _cross(c2_[:, 2], c2_[:, 0]), _cross(c2_[:, 0], c2_[:, 1])],
        1,
    )
    k3 = _dot(c2_[:, 0], adj2[:, 0])
    k2 = (c1_ * adj2).sum(axis=(1, 2))
    k1 = (c2_ * adj1).sum(axis=(1, 2))
    k0 = _dot(c1_[:, 0], adj1[:, 0])
    k2, k1, k0 = k2 / k3, k1 / k3, k0 / k3
    # one real root of the monic cubic g^3 + k2 g^2 + k1 g + k0 (Cardano / trigonometric)
    p = k1 - k2 * k2 / 3.0
    q = (2.0 * k2**3 - 9.0 * k2 * k1) / 27.0 + k0
    disc = q * q / 4.0 + p**3 / 27.0
    one_root = disc > 0
    sq = np.sqrt(np.where(one_root, disc, 0.0))
    g_one = np.cbrt(-q / 2.0 + sq) + np.cbrt(-q / 2.0 - sq) - k2 / 3.0
    p_neg = np.where(one_root, -1.0, np.minimum(p, -1e-300))
    arg = np.clip(3.0 * q / (2.0 * p_neg) * np.sqrt(-3.0 / p_neg), -1.0, 1.0)
    g_three = 2.0 * np.sqrt(-p_neg / 3.0) * np.cos(np.arccos(arg) / 3.0) - k2 / 3.0
    g = np.where(one_root, g_one, g_three)
    for _ in range(2):  # Newton polish
        f = ((g + k2) * g + k1) * g + k0
        df = (3.0 * g + 2.0 * k2) * g + k1
        g = g - np.where(df != 0, f / df, 0.0)
    D0 = D1 + g[:, None, None] * D2
    # eigen-decomposition of D0, which has one zero eigenvalue
    m00, m11, m22 = D0[:, 0, 0], D0[:, 1, 1], D0[:, 2, 2]
    m01, m02, m12 = D0[:, 0, 1], D0[:, 0, 2], D0[:, 1, 2]
    p1 = -m00 - m11 - m22
    p0 = -(m01**2) - m02**2 - m12**2 + m00 * (m11 + m22) + m11 * m22
    dsc = np.sqrt(p1 * p1 / 4.0 - p0)
    sig_a, sig_b = -p1 / 2.0 + dsc, -p1 / 2.0 - dsc
    swap = np.abs(sig_a) < np.abs(sig_b)
    sig1, sig2 = np.where(swap, sig_b, sig_a), np.where(swap, sig_a, sig_b)

    def eigvec(sig: np.ndarray) -> np.ndarray:
        c = sig * sig + m00 * m11 - sig * (m00 + m11) - m01 * m01
        e1 = (sig * m02 + m01 * m12 - m02 * m11) / c
        e2 = (sig * m12 + m01 * m02 - m00 * m12) / c
        n = 1.0 / np.sqrt(1.0 + e1 * e1 + e2 * e2)
        return np.stack([e1 * n, e2 * n, n], -1)

    E0, E1 = eigvec(sig1), eigvec(sig2)
    s = np.sqrt(-sig2 / sig1)
    nX = _cross(dX12, dX13)
    # collinear or repeated world points: no unique pose
    degenerate = ~(_dot(nX, nX) > 1e-12 * a12 * a13) | ~(a12 > 0) | ~(a13 > 0)
    XX = np.stack([dX12, dX13, nX], -1)  # columns
    XX[degenerate] = np.eye(3)
    XXinv = np.linalg.inv(XX)
    a13b23, a23b13 = a13 * b23, a23 * b13
    R_out = np.full((B, 4, 3, 3), np.nan)
    t_out = np.full((B, 4, 3), np.nan)
    for k, sign in enumerate((1.0, -1.0)):
        u = E0 - (sign * s)[:, None] * E1
        u1, u2, u3 = u[:, 0], u[:, 1], u[:, 2]
        sw = np.abs(u1) < np.abs(u2)  # solve for lambda2 instead of lambda1
        piv = np.where(sw, u2, u1)
        w0 = -np.where(sw, u1, u2) / piv
        w1 = -u3 / piv
        qa = np.where(
            sw,
            -a13 * w1 * w1 + 2 * a13b23 * w1 - a13 + a23,
            (a13 - a12) * w1 * w1 + 2.0 * a12 * b13 * w1 - a12,
        )
        qb = np.where(
            sw,
            2 * a13b23 * w0 - 2 * a23b13 - 2 * a13 * w0 * w1,
            -2.0 * a13 * b12 * w1 + 2.0 * a12 * b13 * w0 - 2.0 * w0 * w1 * (a12 - a13),
        )
        qc = np.where(sw, -a13 * w0 * w0 + a23, (a13 - a12) * w0 * w0 - 2.0 * a13 * b12 * w0 + a13)
        qd = qb * qb - 4.0 * qa * qc
        ok_q = qd >= -1e-12
        qs = np.sqrt(np.maximum(qd, 0.0))
        tau1 = np.where(qb > 0, 2.0 * qc / (-qb - qs), 2.0 * qc / (-qb + qs))
        tau2 = qc / (qa * tau1)
        for j, tau in enumerate((tau1, tau2)):
            lam_a = np.sqrt(
                np.where(sw, a13, a23) / (tau * (tau - 2.0 * np.where(sw, b13, b23)) + 1.0)
            )
            lam3 = tau * lam_a
            lam_b = w0 * lam_a + w1 * lam3
            lam1 = np.where(sw, lam_a, lam_b)
            lam2 = np.where(sw, lam_b, lam_a)
            ok = ok_q & ~degenerate & (tau > 0) & (lam1 > 0) & (lam2 > 0) & (lam3 > 0)
            lam1, lam2, lam3 = _refine_lambda(lam1, lam2, lam3, a12, a13, a23, b12, b13, b23)
            v1 = lam1[:, None] * y0 - lam2[:, None] * y1
            v2 = lam1[:, None] * y0 - lam3[:, None] * y2
            YY = np.stack([v1, v2, _cross(v1, v2)], -1)
            R = YY @ XXinv
            t = lam1[:, None] * y0 - (R @ X[:, 0, :, None])[..., 0]
            ok &= np.all(np.isfinite(R), axis=(1, 2)) & np.all(np.isfinite(t), axis=1)
            idx = 2 * k + j
            R_out[ok, idx] = R[ok]
            t_out[ok, idx] = t[ok]
    # a repeated root of the quadratic gives the same solution twice; keep one
    dup = np.all(np.abs(R_out[:, 1::2] - R_out[:, 0::2]) < 1e-9, axis=(2, 3))
    R_out[:, 1::2][dup] = np.nan
    t_out[:, 1::2][dup] = np.nan
    # reject numerically broken solutions (not a rotation)
    RtR = R_out.swapaxes(-1, -2) @ R_out
    bad = ~(np.abs(RtR - np.eye(3)).max(axis=(2, 3)) < 1e-6)
    R_out[bad] = np.nan
    t_out[bad] = np.nan
    return R_out, t_out


def _refine_lambda(
    l1: np.ndarray,
    l2: np.ndarray,
    l3: np.ndarray,
    a12: np.ndarray,
    a13: np.ndarray,
    a23: np.ndarray,
    b12: np.ndarray,
    b13: np.ndarray,
    b23: np.ndarray,
    iterations: int = 3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Newton steps on the three law-of-cosines equations in the depths."""
    for _ in range(iterations):
        r1 = l1 * l1 - 2.0 * l1 * l2 * b12 + l2 * l2 - a12
        r2 = l1 * l1 - 2.0 * l1 * l3 * b13 + l3 * l3 - a13
        r3 = l2 * l2 - 2.0 * l2 * l3 * b23 + l3 * l3 - a23
        x11, x12 = l1 - l2 * b12, l2 - l1 * b12
        x21, x23 = l1 - l3 * b13, l3 - l1 * b13
        x32, x33 = l2 - l3 * b23, l3 - l2 * b23
        det = x11 * x23 * x32 + x12 * x21 * x33
        h = np.where(det != 0, 0.5 / np.where(det != 0, det, 1.0), 0.0)
        l1 = l1 + (-x23 * x32 * r1 - x12 * x33 * r2 + x12 * x23 * r3) * h
        l2 = l2 + (-x21 * x33 * r1 + x11 * x33 * r2 - x11 * x23 * r3) * h
        l3 = l3 + (x21 * x32 * r1 - x11 * x32 * r2 - x12 * x21 * r3) * h
    return l1, l2, l3


def p3p_opencv(points2D: np.ndarray, X: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.solveP3P`` (Ding et al. 2023) per sample; same output layout as Lambda Twist.

    ``points2D`` (B, 3, 2) pixels, ``X`` (B, 3, 3) world points.
    """
    B = X.shape[0]
    R_out = np.full((B, 4, 3, 3), np.nan)
    t_out = np.full((B, 4, 3), np.nan)
    for b in range(B):
        try:
            n, rvecs, tvecs = cv2.solveP3P(
                np.ascontiguousarray(X[b]),
                np.ascontiguousarray(points2D[b]),
                K,
                None,
                flags=cv2.SOLVEPNP_P3P,
            )
        except cv2.error:
            continue
        for k in range(min(int(n), 4)):
            R_out[b, k] = cv2.Rodrigues(rvecs[k])[0]
            t_out[b, k] = tvecs[k].ravel()
    return R_out, t_out
