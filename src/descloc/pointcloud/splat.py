"""A coloured point cloud rendered as a camera sees it: z-buffered disc splats whose size
follows the point spacing and the depth, and the depth at every covered pixel.

A point at depth z covers about ``f h / z`` pixels of the image (``h`` the cloud's point
spacing, ``f`` the focal length in pixels), so its splat is a disc of that diameter times
``scale`` (at least one pixel, at most ``max_radius`` pixels of radius): near points leave no
holes, far ones do not smear. The nearest point wins every pixel (a z-buffer), so a
background splat never covers the foreground; a foreground splat reaches at most its own
radius past the silhouette. Pixels no point covers are ``background`` with depth ``inf``.

Pixels follow COLMAP: pixel (col, row) spans [col, col + 1) x [row, row + 1), its centre is
at (col + 0.5, row + 0.5); projection is the camera's own model, distortion included.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np
import pycolmap
from numpy.typing import NDArray

from descloc.utils.geometry import Pose


@numba.njit(cache=True)
def _box(cu: float, cv: float, r: float, width: int, height: int) -> tuple[int, int, int, int]:
    """The pixel columns and rows (inclusive) a disc of radius ``r`` at (cu, cv) can touch."""
    lo_x = max(int(np.floor(cu - r)), 0)
    hi_x = min(int(np.floor(cu + r)), width - 1)
    lo_y = max(int(np.floor(cv - r)), 0)
    hi_y = min(int(np.floor(cv + r)), height - 1)
    return lo_x, hi_x, lo_y, hi_y


@numba.njit(cache=True)
def _splat(
    uv: NDArray[np.float64],
    depth: NDArray[np.float64],
    radius: NDArray[np.float64],
    colors: NDArray[np.uint8],
    zbuf: NDArray[np.float64],
    index: NDArray[np.int64],
    out: NDArray[np.float64],
    weight: NDArray[np.float64],
    blend: bool,
    tolerance: float,
) -> None:
    """Draw every splat. First pass (``blend`` False): the z-buffer ``zbuf`` and the nearest
    splat ``index`` per pixel. Second pass: every splat of the visible surface (within
    ``tolerance`` of the pixel's nearest depth) adds its colour and depth to ``out`` with a
    Gaussian weight of its distance to the centre (``weight``): the nearest depth alone is
    biased towards the camera where splats overlap."""
    height, width = zbuf.shape
    for k in range(depth.shape[0]):
        r = radius[k]
        z = depth[k]
        cu, cv = uv[k, 0], uv[k, 1]
        lo_x, hi_x, lo_y, hi_y = _box(cu, cv, r, width, height)
        r2 = r * r
        s2 = 2.0 * (0.5 * r) ** 2
        for y in range(lo_y, hi_y + 1):
            dy = y + 0.5 - cv
            for x in range(lo_x, hi_x + 1):
                dx = x + 0.5 - cu
                d2 = dx * dx + dy * dy
                if d2 > r2:
                    continue
                if not blend:
                    if z < zbuf[y, x]:
                        zbuf[y, x] = z
                        index[y, x] = k
                elif z <= zbuf[y, x] * (1.0 + tolerance):
                    w = np.exp(-d2 / s2)
                    for c in range(3):
                        out[y, x, c] += w * colors[k, c]
                    out[y, x, 3] += w * z
                    weight[y, x] += w


def render_splats(
    points3D: NDArray[np.floating],
    colors: NDArray[np.uint8],
    camera: pycolmap.Camera,
    cam_from_world: Pose,
    *,
    spacing: float,
    scale: float = 6.0,
    max_radius: float = 8.0,
    background: int = 0,
    blend: float | None = 0.02,
    fill: float = 0.0,
) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
    """The (H, W, 3) uint8 view of the cloud (``points3D`` (N, 3), ``colors`` (N, 3)) and its
    (H, W) depth along the optical axis (``inf`` where nothing was drawn), at the camera's
    resolution. With ``blend`` (a relative depth tolerance) a pixel's colour is the
    Gaussian-weighted mean of the splats of the visible surface there (surface splatting: no
    blocky discs), otherwise the nearest splat's colour. ``fill`` > 0 fills the holes left
    between splats (pixels at most that many pixels from a covered one) by normalised
    convolution, an isotropic average of the covered pixels around (nearest-pixel filling
    shifts image content towards the side the ties favour); smaller splats filled this way
    bleed less across depth edges than large ones."""
    if not spacing > 0:
        raise ValueError(f"spacing must be positive, got {spacing}")
    w, h = int(camera.width), int(camera.height)
    pc = (cam_from_world.R @ np.asarray(points3D, dtype=np.float64).T).T + cam_from_world.t
    front = pc[:, 2] > 1e-9
    pc, col = pc[front], np.asarray(colors, dtype=np.uint8)[front]
    img = np.full((h, w, 3), background, dtype=np.uint8)
    zbuf = np.full((h, w), np.inf)
    if len(pc) == 0:
        return img, zbuf
    uv = np.asarray(camera.img_from_cam(pc), dtype=np.float64).reshape(-1, 2)
    K = camera.calibration_matrix()
    focal = 0.5 * float(K[0, 0] + K[1, 1])
    radius = np.clip(0.5 * scale * focal * spacing / pc[:, 2], 0.5, max_radius)
    inside = (
        np.isfinite(uv).all(axis=1)
        & (uv[:, 0] > -radius)
        & (uv[:, 0] < w + radius)
        & (uv[:, 1] > -radius)
        & (uv[:, 1] < h + radius)
    )
    uv, depth, radius, col = uv[inside], pc[inside, 2], radius[inside], col[inside]
    index = np.full((h, w), -1, dtype=np.int64)
    uv, col = np.ascontiguousarray(uv), np.ascontiguousarray(col)
    acc = np.zeros((h, w, 4) if blend is not None else (1, 1, 4))  # colour and depth
    weight = np.zeros((h, w) if blend is not None else (1, 1))
    _splat(uv, depth, radius, col, zbuf, index, acc, weight, False, 0.0)
    hit = index >= 0
    if blend is None:
        img[hit] = col[index[hit]]
        return img, zbuf
    _splat(uv, depth, radius, col, zbuf, index, acc, weight, True, blend)
    covered = weight > 0
    mean = acc[covered] / weight[covered, None]
    img[covered] = np.clip(mean[:, :3] + 0.5, 0, 255).astype(np.uint8)
    depth_map = np.full((h, w), np.inf)
    depth_map[covered] = mean[:, 3]  # the visible surface's mean depth, not the nearest splat's
    if fill > 0:
        _fill_holes(img, depth_map, covered, fill)
    return img, depth_map


def _fill_holes(
    img: NDArray[np.uint8], depth: NDArray[np.float64], covered: NDArray[np.bool_], reach: float
) -> None:
    """Fill, in place, the uncovered pixels within ``reach`` pixels of covered ones with the
    Gaussian-weighted mean of the covered pixels around them (colour and depth)."""
    hole = (~covered).astype(np.uint8)
    if not hole.any():
        return
    near = (cv2.distanceTransform(hole, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) <= reach) & ~covered
    if not near.any():
        return
    sigma = max(reach / 2.0, 0.5)
    size = 2 * int(np.ceil(4.0 * sigma)) + 1  # the kernel reaches 4 sigma, as scipy's does

    def blur(a: NDArray[np.float32]) -> NDArray[np.float32]:
        return cv2.GaussianBlur(a, (size, size), sigma, borderType=cv2.BORDER_CONSTANT)

    w = blur(covered.astype(np.float32))
    ok = near & (w > 1e-6)
    stack = np.empty((*covered.shape, 4), np.float32)
    stack[..., :3] = np.where(covered[..., None], img, 0)
    stack[..., 3] = np.where(covered, depth, 0.0)
    v = blur(stack)[ok].astype(np.float64) / w[ok, None]
    img[ok] = np.clip(v[:, :3] + 0.5, 0, 255).astype(np.uint8)
    depth[ok] = v[:, 3]
