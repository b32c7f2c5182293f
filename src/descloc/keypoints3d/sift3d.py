"""Ports of PCL's 3D SIFT keypoints, intensity gradient and RIFT descriptor (PCL 1.15)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

F32 = np.float32
CHUNK_ENTRIES = 2_000_000  # neighbour-matrix entries per chunk (bounds memory)
SIFT_MIN_POINTS = 25
SIFT_EXTREMA_K = 25


@dataclass(kw_only=True)
class Sift3DOptions:
    """Parameters of pcl::SIFTKeypoint."""

    min_scale: float
    n_octaves: int = 4
    n_scales_per_octave: int = 4
    min_contrast: float = 0.0


def intensity_from_rgb(colors_uint8: np.ndarray) -> np.ndarray:
    """PCL's RGB intensity (299 r + 587 g + 114 b) / 1000 on 0..255, as float32."""
    c = np.asarray(colors_uint8, dtype=F32)
    return ((F32(299) * c[:, 0] + F32(587) * c[:, 1] + F32(114) * c[:, 2]) / F32(1000)).astype(F32)


def read_pcd_xyzi(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a PCD's (N,3) float32 xyz and (N,) float32 intensity with open3d."""
    import open3d as o3d

    pc = o3d.t.io.read_point_cloud(str(path))
    xyz = pc.point.positions.numpy().astype(F32)
    if "intensity" not in pc.point:
        raise ValueError(f"{path}: no intensity field")
    inten = pc.point.intensity.numpy().reshape(-1).astype(F32)
    return xyz, inten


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


def _chunks(counts: np.ndarray) -> list[tuple[int, int]]:
    """Split point indices into ranges whose padded neighbour matrix stays bounded."""
    out, start, n = [], 0, counts.size
    while start < n:
        end = start + 1
        kmax = int(counts[start])
        while end < n and max(kmax, int(counts[end])) * (end + 1 - start) <= CHUNK_ENTRIES:
            kmax = max(kmax, int(counts[end]))
            end += 1
        out.append((start, end))
        start = end
    return out


def _sorted_neighbours(
    tree: cKDTree, pts: np.ndarray, q: np.ndarray, radius: float, kmax: int
) -> tuple[np.ndarray, np.ndarray]:
    """Padded neighbour indices and float32 squared distances, ascending; pad: idx -1, d2 inf."""
    r32 = F32(radius)
    _, nn = tree.query(
        q.astype(np.float64), k=max(kmax, 1), distance_upper_bound=float(r32) * 1.0001
    )
    nn = nn.reshape(q.shape[0], -1)
    valid = nn < pts.shape[0]
    safe = np.where(valid, nn, 0)
    diff = pts[safe] - q[:, None, :]
    d2 = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] + diff[..., 2] * diff[..., 2]
    valid &= d2 < r32 * r32
    d2 = np.where(valid, d2, F32(np.inf)).astype(F32)
    o = np.argsort(d2, axis=1, kind="stable")
    d2 = np.take_along_axis(d2, o, axis=1)
    nn = np.where(np.isfinite(d2), np.take_along_axis(safe, o, axis=1), -1)
    return nn, d2


def _dog(pts: np.ndarray, vals: np.ndarray, tree: cKDTree, scales: np.ndarray) -> np.ndarray:
    """PCL computeScaleSpace: (N, len(scales)-1) float32 difference of Gaussians."""
    max_r = F32(3.0) * scales[-1]
    counts = tree.query_ball_point(
        pts.astype(np.float64), float(max_r) * 1.0001, return_length=True
    )
    dog = np.empty((pts.shape[0], scales.size - 1), dtype=F32)
    for a, b in _chunks(np.asarray(counts)):
        nn, d2 = _sorted_neighbours(tree, pts, pts[a:b], float(max_r), int(counts[a:b].max()))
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
    step = max(1, CHUNK_ENTRIES // (k * dog.shape[1]))
    for a in range(0, n, step):
        b = min(n, a + step)
        _, nn = tree.query(pts[a:b].astype(np.float64), k=k)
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
    counts = np.asarray(tree.query_ball_point(qpts, radius, return_length=True))
    out = np.full((pts.shape[0], 3), np.nan)
    for a, b in _chunks(counts):
        kmax = int(counts[a:b].max())
        d, nn = tree.query(qpts[a:b], k=max(kmax, 1), distance_upper_bound=radius * (1 + 1e-12))
        nn = nn.reshape(b - a, -1)
        valid = nn < pts.shape[0]
        safe = np.where(valid, nn, 0)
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
    counts = np.asarray(tree.query_ball_point(centres, radius, return_length=True))
    out = np.zeros((centres.shape[0], nd * ng))
    eps = float(np.finfo(np.float32).eps)
    for a, b in _chunks(np.maximum(counts, 1)):
        kmax = max(int(counts[a:b].max()), 1)
        dist, nn = tree.query(centres[a:b], k=kmax, distance_upper_bound=radius * (1 + 1e-12))
        dist, nn = dist.reshape(b - a, -1), nn.reshape(b - a, -1)
        valid = nn < pts.shape[0]
        safe = np.where(valid, nn, 0)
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
