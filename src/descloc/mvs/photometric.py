"""The photometric depth and normal maps of one reference image: coarse plane sweep,
full-resolution refinement, normals from plane fits, the photometric filter (``ncc_threshold``,
reference texture), and the conversion to COLMAP's MVS pixel convention (see
:mod:`descloc.mvs.cpu_stereo`): the depth written at (row, col) is that of the pixel's
estimated plane along the ray through image point (col, row)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from descloc.mvs.geometric import fit_normals
from descloc.mvs.patchmatch import FieldScorer, patch_match
from descloc.mvs.sweep import plane_sweep
from descloc.mvs.views import ImageCache, Source, View, index_K, relative

if TYPE_CHECKING:
    from descloc.mvs.options import CpuStereoOptions

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


def _colmap_ray_dot(K: F64, n: F32, shape: tuple[int, int]) -> F32:
    """n . ray for the rays COLMAP's MVS uses for pixel (row, col): K^-1 (col, row, 1)."""
    h, w = shape
    rx = ((np.arange(w) - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    ry = ((np.arange(h) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    return n[..., 0] * rx + n[..., 1] * ry + n[..., 2]


def photometric_maps(
    view: View,
    src_views: list[View],
    z_range: tuple[float, float],
    planes: list[tuple[F64, float, float]],
    cache: ImageCache,
    options: CpuStereoOptions,
) -> tuple[F32, F32, dict[str, float]]:
    """Depth (COLMAP convention, 0 = invalid) and normal maps of one reference image."""
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    ref_full = cache.get(view.name, 1.0)
    h, w = ref_full.shape
    if (w, h) != (view.width, view.height):
        raise ValueError(f"{view.name}: image is {w}x{h}, model says {view.width}x{view.height}")
    rels = [relative(view, s) for s in src_views]

    # coarse multi-direction plane sweep
    scale = float(options.coarse_scale)
    ref_c = cache.get(view.name, scale) if scale != 1.0 else ref_full
    hc, wc = ref_c.shape
    Kc = index_K(view.K, wc / w, hc / h)
    srcs_c = []
    for s, (R, t) in zip(src_views, rels, strict=True):
        img = cache.get(s.name, scale) if scale != 1.0 else cache.get(s.name, 1.0)
        hs, ws = img.shape
        srcs_c.append(Source(img, index_K(s.K, ws / s.width, hs / s.height), R, t))
    sweeps = [(np.array([0.0, 0.0, 1.0]), z_range[0], z_range[1]), *planes]
    _, n_c, d_c = plane_sweep(ref_c, Kc, srcs_c, sweeps, z_range, options)
    timing["sweep"] = time.perf_counter() - t0

    # full-resolution refinement
    t1 = time.perf_counter()
    n = cv2.resize(n_c, (w, h), interpolation=cv2.INTER_NEAREST)
    d = cv2.resize(d_c, (w, h), interpolation=cv2.INTER_NEAREST)
    bad = ~(d > 0)
    n[bad] = (0.0, 0.0, 1.0)
    d[bad] = np.float32(math.sqrt(z_range[0] * z_range[1]))
    K = index_K(view.K, 1.0, 1.0)
    srcs = [
        Source(cache.get(s.name, 1.0), index_K(s.K, 1.0, 1.0), R, t)
        for s, (R, t) in zip(src_views, rels, strict=True)
    ]
    scorer = FieldScorer(ref_full, K, srcs, options, z_range)
    baseline = float(np.median([np.linalg.norm(t) for _, t in rels]))
    z_typ = math.sqrt(z_range[0] * z_range[1])
    disparity = max(1.0, K[0, 0] * baseline / z_typ)
    score, n, d = patch_match(scorer, n, d, options.patch_match_iterations, 1.0 / disparity)
    timing["patch_match"] = time.perf_counter() - t1

    valid = (score >= options.ncc_threshold) & scorer.stats.textured
    if options.normal_window_radius > 0:
        z, z_ok = scorer.depth(n, d)
        valid &= z_ok
        n_fit, fit_ok = fit_normals(np.where(valid, z, 0.0), K, options.normal_window_radius)
        a_fit = n_fit[..., 0] * scorer.rx + n_fit[..., 1] * scorer.ry + n_fit[..., 2]
        fit_ok &= valid & (a_fit >= scorer.cos_max_inc * scorer.ray_norm)
        np.copyto(n, n_fit, where=fit_ok[..., None])
        np.copyto(d, (z * a_fit).astype(np.float32), where=fit_ok)  # same point, fitted plane
    a_colmap = _colmap_ray_dot(view.K, n, (h, w))
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(valid & (a_colmap > 0), d / a_colmap, 0.0).astype(np.float32)
    depth[~np.isfinite(depth)] = 0.0
    normals = np.where((depth > 0)[..., None], -n, 0.0).astype(np.float32)
    return depth, normals, timing
