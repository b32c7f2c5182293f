"""Geometry of depth maps: normals from plane fits to a depth map, and the geometric filter
(step 4 of :mod:`descloc.mvs.cpu_stereo`) that keeps a depth when its forward-backward
reprojection through enough source depth maps closes."""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from descloc.mvs.views import View, relative

if TYPE_CHECKING:
    from descloc.mvs.options import CpuStereoOptions

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


def fit_normals(
    depth: F32, K: F64, radius: int, max_rel_rms: float = 0.002
) -> tuple[F32, NDArray[np.bool_]]:
    """Normals (pointing away from the camera) of planes fitted to a depth map (0 = invalid)
    over (2 radius + 1)^2 windows, and where the fit is good: inverse depth is affine in the
    pixel coordinates on a plane, so the fit is a weighted linear least-squares problem
    whose moments are separable filters; rejected where under a third of the window is
    valid or the RMS residual exceeds ``max_rel_rms`` of the inverse depth (two surfaces)."""
    valid = depth > 0
    w = valid.astype(np.float64)
    q = np.where(valid, 1.0 / np.where(valid, depth, 1.0), 0.0)
    off = np.arange(-radius, radius + 1, dtype=np.float64)
    one = np.ones_like(off)

    def filt(a: NDArray, kx: NDArray, ky: NDArray) -> NDArray:
        return cv2.sepFilter2D(a, cv2.CV_64F, kx, ky, borderType=cv2.BORDER_CONSTANT)

    wq = w * q
    s0, sq, sqq = filt(w, one, one), filt(wq, one, one), filt(wq * q, one, one)
    sx, sy = filt(w, off, one), filt(w, one, off)
    sxx, syy, sxy = filt(w, off * off, one), filt(w, one, off * off), filt(w, off, off)
    sxq, syq = filt(wq, off, one), filt(wq, one, off)
    # solve [[sxx sxy sx] [sxy syy sy] [sx sy s0]] (a b g) = (sxq syq sq) by cofactors
    c00 = syy * s0 - sy * sy
    c01 = sx * sy - sxy * s0
    c02 = sxy * sy - syy * sx
    c11 = sxx * s0 - sx * sx
    c12 = sxy * sx - sxx * sy
    c22 = sxx * syy - sxy * sxy
    det = sxx * c00 + sxy * c01 + sx * c02
    ok = valid & (s0 >= (2 * radius + 1) ** 2 / 3.0) & (np.abs(det) > 1e-12)
    det = np.where(ok, det, 1.0)
    a = (c00 * sxq + c01 * syq + c02 * sq) / det
    b = (c01 * sxq + c11 * syq + c12 * sq) / det
    g = (c02 * sxq + c12 * syq + c22 * sq) / det
    res = np.maximum(sqq - (a * sxq + b * syq + g * sq), 0.0) / np.where(ok, s0, 1.0)
    ok &= np.sqrt(res) <= max_rel_rms * np.abs(g)
    h, wd = depth.shape
    cols = np.arange(wd, dtype=np.float64)[None, :]
    rows = np.arange(h, dtype=np.float64)[:, None]
    n = np.stack(
        [a * K[0, 0], b * K[1, 1], g - a * (cols - K[0, 2]) - b * (rows - K[1, 2])], axis=-1
    )
    norm = np.linalg.norm(n, axis=-1)
    ok &= norm > 0
    n /= np.where(ok, norm, 1.0)[..., None]
    return n.astype(np.float32), ok


def geometric_filter(
    view: View,
    depth: F32,
    normals: F32,
    neighbours: list[tuple[View, F32]],
    options: CpuStereoOptions,
) -> tuple[F32, F32]:
    """Keep depths consistent (forward-backward) with enough neighbour depth maps; all maps
    in COLMAP's MVS convention (pixel (row, col) <-> image point (col, row))."""
    h, w = depth.shape
    valid = depth > 0
    count = np.zeros((h, w), np.int32)
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    Kinv = np.linalg.inv(view.K)
    z = depth.astype(np.float64)
    X = np.stack(
        [(Kinv[0, 0] * cols + Kinv[0, 2]) * z, (Kinv[1, 1] * rows + Kinv[1, 2]) * z, z], axis=-1
    )
    for src, src_depth in neighbours:
        R, t = relative(view, src)
        Xs = X @ R.T + t
        zs = Xs[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = src.K[0, 0] * Xs[..., 0] / zs + src.K[0, 2]
            v = src.K[1, 1] * Xs[..., 1] / zs + src.K[1, 2]
        hs, ws = src_depth.shape
        ok = valid & (zs > 0) & (u >= 0) & (v >= 0) & (u <= ws - 1) & (v <= hs - 1)
        uf = np.where(ok, u, 0).astype(np.float32)
        vf = np.where(ok, v, 0).astype(np.float32)
        d_lin = cv2.remap(src_depth, uf, vf, cv2.INTER_LINEAR)
        d_near = cv2.remap(src_depth, uf, vf, cv2.INTER_NEAREST)
        full = cv2.remap((src_depth > 0).astype(np.float32), uf, vf, cv2.INTER_LINEAR)
        ds = np.where(full > 0.999, d_lin, d_near).astype(np.float64)
        uu = np.where(full > 0.999, u, np.round(u))
        vv = np.where(full > 0.999, v, np.round(v))
        ok &= ds > 0
        Kis = np.linalg.inv(src.K)
        Xb = np.stack(
            [(Kis[0, 0] * uu + Kis[0, 2]) * ds, (Kis[1, 1] * vv + Kis[1, 2]) * ds, ds], axis=-1
        )
        Xr = (Xb - t) @ R  # back into the reference frame
        with np.errstate(divide="ignore", invalid="ignore"):
            ur = view.K[0, 0] * Xr[..., 0] / Xr[..., 2] + view.K[0, 2]
            vr = view.K[1, 1] * Xr[..., 1] / Xr[..., 2] + view.K[1, 2]
            reproj = np.hypot(ur - cols, vr - rows)
            rel = np.abs(zs - ds) / ds
        ok &= (reproj <= options.geom_max_reproj_px) & (rel <= options.geom_max_rel_depth_diff)
        count += ok
    keep = count >= options.geom_consistency_views
    return np.where(keep, depth, 0.0).astype(np.float32), np.where(
        keep[..., None], normals, 0.0
    ).astype(np.float32)
