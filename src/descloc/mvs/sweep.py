"""The coarse plane sweep (step 2 of :mod:`descloc.mvs.cpu_stereo`).

Several plane *directions* are swept (Gallup et al. 2007): the fronto-parallel one plus the
scene's dominant planes, so slanted planes seen at grazing angles get exact window warps. Each
plane induces one homography per source (``cv2.warpPerspective``); planes are sampled uniformly
in inverse distance, no hypothesis moving a pixel by more than ``sweep_step_px``; the winner is
refined by a parabola through its neighbours' scores.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from descloc.mvs.ncc import RefStats, TopK, top_k
from descloc.mvs.views import Source

if TYPE_CHECKING:
    from descloc.mvs.options import CpuStereoOptions

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


def plane_sweep(
    ref_img: F32,
    K: F64,
    sources: list[Source],
    sweeps: list[tuple[F64, float, float]],
    z_range: tuple[float, float],
    options: CpuStereoOptions,
) -> tuple[F32, F32, F32]:
    """Best plane per pixel over all sweep directions: (score, normals (H, W, 3), d).

    Long: the CPU stereo's inner loop (every sweep direction and depth, the best plane per
    pixel updated in place), one function so that its per-pixel buffers stay local to it.
    """
    h, w = ref_img.shape
    stats = RefStats(ref_img, options.coarse_window_radius, options.min_texture_std)
    Kinv = np.linalg.inv(K)
    xs = np.arange(w, dtype=np.float32)[None, :]
    ys = np.arange(h, dtype=np.float32)[:, None]
    rx = (Kinv[0, 0] * xs + Kinv[0, 2]).astype(np.float32)
    ry = (Kinv[1, 1] * ys + Kinv[1, 2]).astype(np.float32)
    ray_norm = np.sqrt(rx * rx + ry * ry + 1.0).astype(np.float32)
    z_min, z_max = z_range
    k = top_k(options.top_k, len(sources))
    cos_max_inc = np.float32(math.cos(math.radians(options.max_incidence_deg)))
    baseline = max(np.linalg.norm(s.t) for s in sources)
    focal = float(max(K[0, 0], K[1, 1]))

    best = np.full((h, w), -np.inf, np.float32)
    best_n = np.zeros((h, w, 3), np.float32)
    best_d = np.zeros((h, w), np.float32)
    H0s = [s.K @ s.R @ Kinv for s in sources]
    if not options.sweep_exact_ncc:
        ref_norm = stats.normalized(ref_img)
        src_norm = [stats.normalized(s.image) for s in sources]
    for n, d_lo, d_hi in sweeps:
        n = n.astype(np.float64)
        a = (n[0] * rx + n[1] * ry + n[2]).astype(np.float32)  # n . ray (ray z = 1)
        usable = a >= cos_max_inc * ray_norm
        if not usable.any():
            continue
        # inverse plane distances: steps moving any pixel by at most sweep_step_px
        a_max = float(a[usable].max())
        inv_lo, inv_hi = 1.0 / d_hi, 1.0 / d_lo
        motion = focal * baseline * a_max * (inv_hi - inv_lo)
        num = int(np.clip(math.ceil(motion / options.sweep_step_px) + 1, 3, options.num_depths))
        inv_ds = np.linspace(inv_lo, inv_hi, num)
        step = inv_ds[1] - inv_ds[0]
        H1s = [np.outer(s.K @ s.t, Kinv.T @ n) for s in sources]

        dir_best = np.full((h, w), -np.inf, np.float32)
        dir_idx = np.zeros((h, w), np.int32)
        s_minus = np.full((h, w), np.nan, np.float32)
        s_plus = np.full((h, w), np.nan, np.float32)
        prev = np.full((h, w), np.nan, np.float32)
        for hi, inv_d in enumerate(inv_ds):
            z = np.float32(1.0 / inv_d) / a  # depth of each pixel's ray on this plane
            ok = usable & (z >= z_min) & (z <= z_max)
            top = TopK((h, w), k)
            for si, (s, H0, H1) in enumerate(zip(sources, H0s, H1s, strict=True)):
                H = H0 + inv_d * H1
                if not options.sweep_exact_ncc:
                    # locally normalised images: correlation = window mean of the product;
                    # outside the source the border value 0 contributes nothing
                    warped = cv2.warpPerspective(
                        src_norm[si],
                        H,
                        (w, h),
                        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                        borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0.0,
                    )
                    warped *= ref_norm
                    ncc = stats.box(warped)
                    top.add(ncc)
                    continue
                # outside the source: the border value -1 (images are 0..1) marks the pixel
                # and spoils the NCC of windows that reach outside
                warped = cv2.warpPerspective(
                    s.image,
                    H,
                    (w, h),
                    flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=-1.0,
                )
                ncc = stats.ncc(warped)
                outside = warped < 0
                if H[2, 2] + min(0.0, H[2, 0] * (w - 1)) + min(0.0, H[2, 1] * (h - 1)) <= 0:
                    outside |= (H[2, 0] * xs + (H[2, 1] * ys + H[2, 2])) <= 0  # behind source
                ncc[outside] = -1.0
                top.add(ncc)
            score = top.mean()
            score[~ok] = -np.inf
            if hi > 0:
                np.copyto(s_plus, score, where=dir_idx == hi - 1)
            better = score > dir_best
            np.copyto(s_minus, prev, where=better)
            s_plus[better] = np.nan
            np.copyto(dir_best, score, where=better)
            dir_idx[better] = hi
            prev = score
        # sub-hypothesis refinement: parabola through the winner and its neighbours
        with np.errstate(invalid="ignore", divide="ignore"):
            denom = s_minus - 2 * dir_best + s_plus
            offset = 0.5 * (s_minus - s_plus) / denom
        offset = np.where(np.isfinite(offset) & (denom < 0), np.clip(offset, -0.5, 0.5), 0.0)
        inv_d_map = inv_ds[dir_idx] + offset * step
        take = dir_best > best
        best[take] = dir_best[take]
        best_n[take] = n.astype(np.float32)
        best_d[take] = (1.0 / inv_d_map[take]).astype(np.float32)
    best[~stats.textured] = -np.inf
    return best, best_n, best_d
