"""Baked lighting: ambient light with ambient occlusion plus a sun with cast shadows.

Lambertian per face, computed once per chart by casting rays against the scene's mesh and
multiplied into the texture atlas (:mod:`descloc.synthetic.atlas`), so the images and the
scanner colours see the same shading.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from descloc.synthetic.layout import Chart, unit

Array = NDArray[np.float64]

SUN_DIR = np.array([0.45, 0.75, 0.85]) / np.linalg.norm([0.45, 0.75, 0.85])  # towards the sun
AMBIENT = 0.42  # sky light on an unoccluded surface
SUN = 0.62  # sun light on a surface facing the sun


def _hemisphere(rng: np.random.Generator, n: int, k: int, normal: Array) -> NDArray[np.float32]:
    """(n, k, 3) cosine-weighted directions around ``normal``, flipped above the horizon for
    surfaces that do not face down (so the ground does not count as occluding the sky)."""
    r1, r2 = rng.random((n, k)), rng.random((n, k))
    r1 = (r1 + np.arange(k)[None, :]) / k  # stratified in the polar angle
    rad, phi = np.sqrt(r1), 2 * np.pi * r2
    local = np.stack([rad * np.cos(phi), rad * np.sin(phi), np.sqrt(1 - r1)], axis=-1)
    t1 = unit(np.cross(normal, [0.3, 0.5, 0.8] if abs(normal[2]) < 0.9 else [1.0, 0, 0]))
    t2 = np.cross(normal, t1)
    d = local @ np.stack([t1, t2, normal])
    if normal[2] > -0.5:
        d[..., 2] = np.abs(d[..., 2])
    return d.astype(np.float32)


def lightmap(
    rng: np.random.Generator, ch: Chart, scene: o3d.t.geometry.RaycastingScene, tpm: float
) -> NDArray[np.float32]:
    """Ambient (with ambient occlusion) plus sun (Lambertian, cast shadows) per texel."""
    n = ch.normal

    def grid(step_m: float) -> tuple[NDArray[np.float32], tuple[int, int]]:
        gw = max(2, math.ceil(ch.width_m / step_m))
        gh = max(2, math.ceil(ch.height_m / step_m))
        a = (np.arange(gw) + 0.5) * ch.width_m / gw
        bb = (np.arange(gh) + 0.5) * ch.height_m / gh
        p = ch.tl + a[None, :, None] * ch.u + bb[:, None, None] * ch.v + 0.004 * n
        return p.reshape(-1, 3).astype(np.float32), (gh, gw)

    def resize(m: NDArray[np.float32]) -> NDArray[np.float32]:
        return cv2.resize(m, (ch.tw, ch.th), interpolation=cv2.INTER_LINEAR)

    cos_sun = float(n @ SUN_DIR)
    if cos_sun > 0:
        p, shape = grid(max(0.02, 1.5 / tpm))
        rays = np.concatenate([p, np.broadcast_to(SUN_DIR.astype(np.float32), p.shape)], 1)
        occ = scene.test_occlusions(o3d.core.Tensor(rays)).numpy()
        sun = resize((~occ).astype(np.float32).reshape(shape)) * (SUN * cos_sun)
    else:
        sun = np.zeros((ch.th, ch.tw), np.float32)
    k = 16
    p, shape = grid(0.08)
    d = _hemisphere(rng, len(p), k, n)
    rays = np.concatenate([np.broadcast_to(p[:, None, :], d.shape), d], -1).reshape(-1, 6)
    occ = scene.test_occlusions(o3d.core.Tensor(rays), tfar=4.0).numpy().reshape(-1, k)
    ao = 1.0 - occ.mean(axis=1).reshape(shape).astype(np.float32)
    ao = cv2.GaussianBlur(ao, (3, 3), 0)
    return resize(AMBIENT * (0.45 + 0.55 * ao)) + sun
