"""Images and depth maps of the assembled scene from a pose, ray cast on the CPU.

Rays are cast with open3d's ``RaycastingScene``: 4 rotated-grid samples per pixel for the
colour, trilinear mip-mapped bilinear texture lookups in the shaded atlas (the mip level from
each sample's texel footprint), a sky gradient where a ray misses. Depth is the z-depth of the
pixel-centre ray (COLMAP convention: the centre of the top-left pixel is (0.5, 0.5)).
"""

from __future__ import annotations

import cv2
import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from descloc.synthetic.atlas import Scene
from descloc.utils.geometry import Pose

Image = NDArray[np.uint8]

SKY_HORIZON = np.array([0.86, 0.89, 0.93], dtype=np.float32)
SKY_ZENITH = np.array([0.40, 0.58, 0.88], dtype=np.float32)
# rotated-grid supersampling offsets (pixels) and their spacing for the mip-map level
SS_OFFSETS = ((-0.125, -0.375), (0.375, -0.125), (0.125, 0.375), (-0.375, 0.125))
SS_SPACING = 0.5


def bilinear(img: Image, x: NDArray[np.float32], y: NDArray[np.float32]) -> NDArray[np.float32]:
    """Bilinear lookup at (N,) texel coordinates (texel centres at integers), (N, 3) float."""
    n = len(x)
    cols = 1024
    rows = -(-n // cols)
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(
        img,
        mx.reshape(rows, cols),
        my.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return out.reshape(-1, 3)[:n].astype(np.float32)


def _trilinear(
    levels: list[Image], x: NDArray[np.float32], y: NDArray[np.float32], lod: NDArray[np.float32]
) -> NDArray[np.float32]:
    """Mip-mapped lookup: bilinear in the two levels around ``lod``, blended linearly."""
    lod = np.clip(lod, 0.0, len(levels) - 1.0)
    out = np.zeros((len(x), 3), np.float32)
    for lv, img in enumerate(levels):
        wt = np.maximum(0.0, 1.0 - np.abs(lod - lv)).astype(np.float32)
        m = np.flatnonzero(wt)
        s = np.float32(2.0**-lv)
        if len(m) > len(x) // 2:
            out += wt[:, None] * bilinear(img, x * s, y * s)
        elif len(m):
            out[m] += wt[m, None] * bilinear(img, x[m] * s, y[m] * s)
    return out


def _sky(d: NDArray[np.float32]) -> NDArray[np.float32]:
    el = np.clip(d[:, 2] / np.linalg.norm(d, axis=1), 0.0, 1.0)[:, None] ** 0.6
    return (SKY_HORIZON + (SKY_ZENITH - SKY_HORIZON) * el) * 255.0


def render(
    scene: Scene, pose: Pose, width: int, height: int, focal: float, texels_per_m: float
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Noise-free RGB (H, W, 3) in 0..255 and z-depth (H, W) in metres (0 = no hit)."""
    w, h, f = width, height, float(focal)
    cx, cy = w / 2.0, h / 2.0
    offsets = ((0.0, 0.0), *SS_OFFSETS)
    u = np.arange(w, dtype=np.float32) + 0.5
    v = np.arange(h, dtype=np.float32) + 0.5
    R = pose.R.astype(np.float32)  # rows: camera axes in world coordinates
    rays = np.empty((len(offsets), h, w, 6), np.float32)
    rays[..., :3] = pose.center.astype(np.float32)
    for k, (ox, oy) in enumerate(offsets):
        xs = ((u + ox - cx) / f)[None, :, None]
        ys = ((v + oy - cy) / f)[:, None, None]
        rays[k, ..., 3:] = xs * R[0] + ys * R[1] + R[2]  # camera-z 1: t_hit is the z-depth
    rays = rays.reshape(len(offsets), h * w, 6)
    d = rays[..., 3:]
    hit = scene.raycaster.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    depth = np.where(np.isfinite(t[0]), t[0], 0.0).reshape(h, w).astype(np.float32)

    t = t[1:].reshape(-1)
    dd = d[1:].reshape(-1, 3)
    ok = np.isfinite(t)
    colour = np.empty((len(t), 3), np.float32)
    colour[~ok] = _sky(dd[~ok])
    tri = hit["primitive_ids"].numpy()[1:].reshape(-1)[ok].astype(np.int64)
    bary = hit["primitive_uvs"].numpy()[1:].reshape(-1, 2)[ok]
    uv0 = scene.tri_uv[:, 0]
    e1 = scene.tri_uv[:, 1] - uv0
    e2 = scene.tri_uv[:, 2] - uv0
    sx = uv0[tri, 0] + bary[:, 0] * e1[tri, 0] + bary[:, 1] * e2[tri, 0]
    sy = uv0[tri, 1] + bary[:, 0] * e1[tri, 1] + bary[:, 1] * e2[tri, 1]
    dok = dd[ok]
    dn = np.sqrt(np.einsum("ij,ij->i", dok, dok))
    cos = np.abs(np.einsum("ij,ij->i", dok, scene.tri_normal[tri])) / dn
    footprint = (texels_per_m * SS_SPACING / f) * t[ok] * dn / np.sqrt(np.maximum(cos, 0.02))
    lod = np.log2(np.maximum(footprint, 1e-6)).astype(np.float32)
    colour[ok] = _trilinear(scene.atlas, sx, sy, lod)
    rgb = colour.reshape(len(SS_OFFSETS), h, w, 3).mean(axis=0)
    return rgb, depth
