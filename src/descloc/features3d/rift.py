"""Port of PCL's RIFT descriptor, ``pcl::RIFTEstimation`` (PCL 1.15). The algorithm as
implemented and PCL's conformance value: docs/pcl_algorithms.md."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from descloc.features3d.neighbours import ball_neighbourhoods


def rift_descriptors(
    points: np.ndarray,
    gradients: np.ndarray,
    keypoints_idx_or_positions: np.ndarray,
    *,
    radius: float,
    n_distance_bins: int = 4,
    n_gradient_bins: int = 8,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """pcl::RIFTEstimation: (K, Nd*Ng) unit-L2 descriptors, bin index g*Nd + d."""
    pts = np.asarray(points, dtype=np.float64)
    grads = np.asarray(gradients, dtype=np.float64)
    kp = np.asarray(keypoints_idx_or_positions)
    centres = pts[kp.astype(np.int64)] if kp.ndim == 1 else kp.astype(np.float64)
    nd, ng = n_distance_bins, n_gradient_bins
    tree = cKDTree(pts) if tree is None else tree  # a KD-tree of points, or built here
    out = np.zeros((centres.shape[0], nd * ng))
    eps = float(np.finfo(np.float32).eps)
    for a, b, dist, valid, safe in ball_neighbourhoods(tree, centres, radius):
        g = grads[safe]
        off = pts[safe] - centres[a:b, None, :]
        onorm = np.linalg.norm(off, axis=2)
        # an offset below float32 resolution is the centre itself (PCL: zero offset, theta
        # pi/2); a keypoint stored as float32 must not get a random direction from rounding
        far = onorm > radius * 1e-6
        vhat = np.where(far[..., None], off / np.where(far, onorm, 1)[..., None], 0)
        m = np.linalg.norm(g, axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            theta = np.arccos(np.einsum("nki,nki->nk", g, vhat) / m)
        theta = np.where(np.isfinite(theta), theta, 0.0)
        m = np.where(valid & np.isfinite(m), m, 0.0)
        d = nd * np.where(valid, dist, 0.0) / (radius + eps)
        ang = ng * theta / (np.pi + eps)
        hist = np.zeros((b - a, ng, nd))
        rows = np.broadcast_to(np.arange(b - a)[:, None], d.shape)
        for dk in (-1, 0, 1):
            kd = np.floor(d).astype(np.int64) + dk
            okd = (kd >= np.ceil(d - 1)) & (kd <= np.floor(d + 1)) & (kd >= 0) & (kd <= nd - 1)
            wd = 1.0 - np.abs(d - kd)
            for gk in (-1, 0, 1):
                kg = np.floor(ang).astype(np.int64) + gk
                okg = (kg >= np.ceil(ang - 1)) & (kg <= np.floor(ang + 1))
                wg = 1.0 - np.abs(ang - kg)
                sel = okd & okg & valid
                np.add.at(
                    hist,
                    (rows[sel], (kg[sel] + ng) % ng, kd[sel]),
                    (wd * wg * m)[sel],
                )
        out[a:b] = hist.reshape(b - a, ng * nd)
    nrm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(nrm > 0, nrm, 1.0)


__all__ = ["rift_descriptors"]
