"""Port of PCL's 3D SIFT keypoints, ``pcl::SIFTKeypoint`` (PCL 1.15): voxel-grid octaves, the
difference-of-Gaussians scale space and its extrema. The algorithm as implemented and PCL's
conformance values: docs/pcl_algorithms.md."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from descloc.features3d.neighbours import PADDED_CHUNK_ENTRIES, sorted_neighbourhoods, workers

F32 = np.float32
SIFT_MIN_POINTS = 25
SIFT_EXTREMA_K = 25


@dataclass(kw_only=True)
class Sift3DOptions:
    """Parameters of pcl::SIFTKeypoint."""

    min_scale: float
    n_octaves: int = 4
    n_scales_per_octave: int = 4
    min_contrast: float = 0.0


def voxel_grid(
    points: np.ndarray, values: np.ndarray, leaf: float
) -> tuple[np.ndarray, np.ndarray]:
    """pcl::VoxelGrid with all-field centroids, output ordered by PCL's linear voxel index."""
    p = np.asarray(points, dtype=F32)
    v = np.asarray(values, dtype=F32)
    ok = np.isfinite(p).all(axis=1)
    p, v = p[ok], v[ok]
    inv = F32(1.0) / F32(leaf)
    min_b = np.floor(p.min(axis=0) * inv).astype(np.int64)
    max_b = np.floor(p.max(axis=0) * inv).astype(np.int64)
    div = max_b - min_b + 1
    ijk = np.floor(p * inv).astype(np.int64) - min_b
    idx = ijk[:, 0] + ijk[:, 1] * div[0] + ijk[:, 2] * (div[0] * div[1])
    order = np.argsort(idx, kind="stable")
    sidx = idx[order]
    starts = np.flatnonzero(np.r_[True, sidx[1:] != sidx[:-1]])
    counts = np.diff(np.r_[starts, sidx.size]).astype(np.float64)
    data = np.column_stack([p[order], v[order]]).astype(np.float64)
    cent = (np.add.reduceat(data, starts, axis=0) / counts[:, None]).astype(F32)
    return cent[:, :3].copy(), cent[:, 3].copy()


def _dog(pts: np.ndarray, vals: np.ndarray, tree: cKDTree, scales: np.ndarray) -> np.ndarray:
    """PCL computeScaleSpace: (N, len(scales)-1) float32 difference of Gaussians."""
    max_r = F32(3.0) * scales[-1]
    dog = np.empty((pts.shape[0], scales.size - 1), dtype=F32)
    for a, b, nn, d2 in sorted_neighbourhoods(tree, pts, float(max_r)):
        v = np.where(nn >= 0, vals[np.maximum(nn, 0)], F32(0))
        prev = None
        for i, s in enumerate(scales):
            s2 = F32(s) * F32(s)
            inside = d2 <= F32(9) * s2
            w = np.where(inside, np.exp(F32(-0.5) * np.where(inside, d2, 0) / s2), F32(0))
            w = w.astype(F32)
            # sequential float32 accumulation in ascending distance order, as PCL's loop
            num = np.cumsum(v * w, axis=1, dtype=F32)[:, -1]
            den = np.cumsum(w, axis=1, dtype=F32)[:, -1]
            resp = (num / den).astype(F32)
            if prev is not None:
                dog[a:b, i - 1] = resp - prev
            prev = resp
    return dog


def _extrema(
    pts: np.ndarray, tree: cKDTree, dog: np.ndarray, min_contrast: float
) -> tuple[np.ndarray, np.ndarray]:
    """PCL findScaleSpaceExtrema over 25 nearest neighbours: (point index, scale index)."""
    k = min(SIFT_EXTREMA_K, pts.shape[0])
    n = pts.shape[0]
    mn = np.empty_like(dog)
    mx = np.empty_like(dog)
    step = max(1, PADDED_CHUNK_ENTRIES // (k * dog.shape[1]))
    for a in range(0, n, step):
        b = min(n, a + step)
        _, nn = tree.query(pts[a:b].astype(np.float64), k=k, workers=workers())
        nd = dog[nn.reshape(b - a, k)]  # (chunk, k, S+2)
        mn[a:b], mx[a:b] = nd.min(axis=1), nd.max(axis=1)
    mc = F32(min_contrast)
    n_sc = dog.shape[1]
    is_min = np.zeros((pts.shape[0], n_sc), dtype=bool)
    is_max = np.zeros_like(is_min)
    for j in range(1, n_sc - 1):
        val = dog[:, j]
        ok = np.abs(val) >= mc
        is_min[:, j] = ok & (val == mn[:, j]) & (val < mn[:, j - 1]) & (val < mn[:, j + 1])
        is_max[:, j] = (
            ok & ~is_min[:, j] & (val == mx[:, j]) & (val > mx[:, j - 1]) & (val > mx[:, j + 1])
        )
    # row-major nonzero: point order, then scale order, as PCL appends them
    hits_p, hits_s = np.nonzero(is_min | is_max)
    return hits_p, hits_s


def sift3d_keypoints(
    points: np.ndarray, intensity: np.ndarray, options: Sift3DOptions
) -> tuple[np.ndarray, np.ndarray]:
    """pcl::SIFTKeypoint: (K,3) float32 keypoint positions and (K,) float32 scales."""
    if options.min_scale <= 0 or options.n_octaves <= 0 or options.n_scales_per_octave <= 0:
        raise ValueError("min_scale, n_octaves and n_scales_per_octave must be positive")
    if options.min_contrast < 0:
        raise ValueError("min_contrast must be >= 0")
    pts = np.asarray(points, dtype=F32)
    vals = np.asarray(intensity, dtype=F32).reshape(-1)
    n_s = options.n_scales_per_octave
    scale = F32(options.min_scale)
    out_p: list[np.ndarray] = []
    out_s: list[np.ndarray] = []
    for _ in range(options.n_octaves):
        pts, vals = voxel_grid(pts, vals, float(scale))
        if pts.shape[0] < SIFT_MIN_POINTS:
            break
        tree = cKDTree(pts.astype(np.float64))
        expo = (np.arange(n_s + 3, dtype=F32) - F32(1)) / F32(n_s)
        scales = (scale * np.power(F32(2), expo)).astype(F32)
        dog = _dog(pts, vals, tree, scales)
        ip, js = _extrema(pts, tree, dog, options.min_contrast)
        out_p.append(pts[ip])
        out_s.append(scales[js])
        scale = F32(scale * F32(2))
    if not out_p:
        return np.zeros((0, 3), dtype=F32), np.zeros(0, dtype=F32)
    return np.concatenate(out_p), np.concatenate(out_s)


__all__ = ["Sift3DOptions", "sift3d_keypoints", "voxel_grid"]
