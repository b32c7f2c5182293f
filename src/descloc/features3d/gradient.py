"""Port of PCL's intensity gradient, ``pcl::IntensityGradientEstimation`` (PCL 1.15), and PCL's
intensity of RGB points. The algorithm as implemented: docs/pcl_algorithms.md."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from descloc.features3d.neighbours import ball_neighbourhoods

F32 = np.float32


def intensity_from_rgb(colors_uint8: np.ndarray) -> np.ndarray:
    """PCL's RGB intensity (299 r + 587 g + 114 b) / 1000 on 0..255, as float32."""
    c = np.asarray(colors_uint8, dtype=F32)
    return ((F32(299) * c[:, 0] + F32(587) * c[:, 1] + F32(114) * c[:, 2]) / F32(1000)).astype(F32)


def _pinv_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched pseudo-inverse solve via eigen-decomposition (tiny eigenvalues -> 0)."""
    lam, vec = np.linalg.eigh(a)
    tol = np.abs(lam).max(axis=1, keepdims=True) * 1e-6
    inv = np.where(np.abs(lam) > tol, 1.0 / np.where(np.abs(lam) > tol, lam, 1.0), 0.0)
    y = np.einsum("nji,nj->ni", vec, b) * inv
    return np.einsum("nij,nj->ni", vec, y)


def intensity_gradient(
    points: np.ndarray,
    normals: np.ndarray | None,
    intensity: np.ndarray,
    *,
    radius: float,
    at: np.ndarray | None = None,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """pcl::IntensityGradientEstimation: (N,3) tangential gradients, NaN with < 3 neighbours.

    With ``at`` (indices), only those points' gradients are computed (the others stay NaN);
    their neighbourhoods still use the whole cloud. ``tree``: a KD-tree of ``points`` already
    built by the caller."""
    pts = np.asarray(points, dtype=np.float64)
    inten = np.asarray(intensity, dtype=np.float64).reshape(-1)
    if radius <= 0:
        raise ValueError(f"intensity_gradient: radius must be positive, got {radius}")
    tree = cKDTree(pts) if tree is None else tree
    where = np.arange(pts.shape[0]) if at is None else np.asarray(at, dtype=np.int64)
    qpts = pts[where]
    out = np.full((pts.shape[0], 3), np.nan)
    for a, b, _, valid, safe in ball_neighbourhoods(tree, qpts, radius):
        w = valid.astype(np.float64)
        cnt = w.sum(axis=1)
        good = cnt >= 3
        c = np.maximum(cnt, 1)[:, None]
        q = pts[safe]
        cen = (q * w[..., None]).sum(axis=1) / c
        ibar = (inten[safe] * w).sum(axis=1) / c[:, 0]
        dp = (q - cen[:, None, :]) * w[..., None]
        di = (inten[safe] - ibar[:, None]) * w
        amat = np.einsum("nki,nkj->nij", dp, dp)
        bvec = np.einsum("nki,nk->ni", dp, di)
        if normals is None:
            _, vec = np.linalg.eigh(amat)
            nrm = vec[:, :, 0]
        else:
            nrm = np.asarray(normals, dtype=np.float64)[where[a:b]]
        x = _pinv_solve(amat, bvec)
        g = x - nrm * np.einsum("ni,ni->n", nrm, x)[:, None]
        g[~good] = np.nan
        out[where[a:b]] = g
    return out


__all__ = ["intensity_from_rgb", "intensity_gradient"]
