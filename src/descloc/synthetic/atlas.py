"""The assembled scene: the mesh of the charts' quads and one shaded, mip-mapped texture atlas.

Each chart's texture (:mod:`descloc.synthetic.materials`) is multiplied by its lightmap
(:mod:`descloc.synthetic.lighting`), padded by edge replication (so that coarser mip levels do
not bleed between charts) and shelf-packed into the atlas; every triangle corner carries its
level-0 atlas texel coordinates.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import open3d as o3d
from numpy.typing import NDArray
from tqdm import tqdm

from descloc.synthetic.layout import Builder, Chart, Solid, build_scene
from descloc.synthetic.lighting import lightmap
from descloc.synthetic.materials import texture

logger = logging.getLogger(__name__)

Image = NDArray[np.uint8]

PAD = 16  # texels of edge replication around each chart in the atlas (mip-map bleeding)
MIP_LEVELS = 4


@dataclass
class Scene:
    """The assembled scene: triangles, per-corner atlas coordinates and the shaded atlas."""

    vertices: NDArray[np.float32]  # (V, 3)
    triangles: NDArray[np.int32]  # (T, 3)
    tri_uv: NDArray[np.float32]  # (T, 3, 2) level-0 atlas texel coordinates (x, y)
    tri_normal: NDArray[np.float32]  # (T, 3)
    atlas: list[Image]  # mip levels of the shaded atlas, RGB
    solids: list[Solid]
    facades: list[dict[str, Any]]
    raycaster: o3d.t.geometry.RaycastingScene


def _pack(charts: list[Chart]) -> tuple[int, int]:
    """Shelf-pack the charts (with padding) into an atlas; returns its (width, height)."""
    align = 2 ** (MIP_LEVELS - 1)

    def up(n: int) -> int:
        return -(-n // align) * align

    widest = max(up(c.tw + 2 * PAD) for c in charts)
    area = sum(up(c.tw + 2 * PAD) * up(c.th + 2 * PAD) for c in charts)
    aw = max(widest, up(int(math.sqrt(area) * 1.15)))
    x = y = shelf = 0
    for i in sorted(range(len(charts)), key=lambda k: (-charts[k].th, k)):
        c = charts[i]
        sw, sh = up(c.tw + 2 * PAD), up(c.th + 2 * PAD)
        if x + sw > aw:
            x, y, shelf = 0, y + shelf, 0
        c.ox, c.oy = x + PAD, y + PAD
        x += sw
        shelf = max(shelf, sh)
    ah = up(y + shelf)
    if max(aw, ah) >= 32767:  # cv2.remap limit
        raise ValueError(f"Texture atlas {aw}x{ah} too large: lower texels_per_m")
    return aw, ah


def _mesh_arrays(
    b: Builder,
) -> tuple[NDArray[np.float32], NDArray[np.int32], NDArray[np.float32], NDArray[np.float32]]:
    verts, uvs, normals = [], [], []
    for ci, a0, a1, b0, b1 in b.quads:
        c = b.charts[ci]
        corners_ab = [(a0, b0), (a0, b1), (a1, b1), (a1, b0)]  # TL, BL, BR, TR
        for a, bb in corners_ab:
            verts.append(c.tl + a * c.u + bb * c.v)
            uvs.append((c.ox + a * c.tw / c.width_m - 0.5, c.oy + bb * c.th / c.height_m - 0.5))
        normals.append(c.normal)
    v = np.asarray(verts, np.float32)
    uv = np.asarray(uvs, np.float32).reshape(-1, 4, 2)
    q = np.arange(len(b.quads), dtype=np.int32)[:, None] * 4
    tris = np.concatenate([q + [0, 1, 2], q + [0, 2, 3]], axis=1).reshape(-1, 3)
    tri_uv = np.stack([uv[:, [0, 1, 2]], uv[:, [0, 2, 3]]], axis=1).reshape(-1, 3, 2)
    tri_n = np.repeat(np.asarray(normals, np.float32), 2, axis=0)
    return v, tris.astype(np.int32), tri_uv, tri_n


def assemble(seed: int, texels_per_m: float, blocks: int = 1) -> Scene:
    """Build the mesh (the street corner and ``blocks`` - 1 further blocks), generate and light
    the textures, pack them into a mip-mapped atlas."""
    tpm = float(texels_per_m)
    b, facades = build_scene(tpm, blocks)
    aw, ah = _pack(b.charts)
    v, tris, tri_uv, tri_n = _mesh_arrays(b)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(tris.astype(np.uint32)))
    t0 = time.perf_counter()
    atlas = np.zeros((ah, aw, 3), np.uint8)
    for i, ch in enumerate(tqdm(b.charts, desc="textures", unit="chart", leave=False)):
        rng = np.random.default_rng([seed, 1, i])
        albedo = texture(rng, ch, tpm).astype(np.float32)
        light = lightmap(np.random.default_rng([seed, 2, i]), ch, rc, tpm)
        shaded = np.clip(albedo * light[..., None] + 0.5, 0, 255).astype(np.uint8)
        padded = cv2.copyMakeBorder(shaded, PAD, PAD, PAD, PAD, cv2.BORDER_REPLICATE)
        atlas[ch.oy - PAD : ch.oy + ch.th + PAD, ch.ox - PAD : ch.ox + ch.tw + PAD] = padded
    levels = [atlas]
    for _ in range(MIP_LEVELS - 1):
        levels.append(cv2.pyrDown(levels[-1]))
    logger.info(
        "scene: %d charts, %d triangles, atlas %dx%d, textures+lighting %.1f s",
        len(b.charts),
        len(tris),
        aw,
        ah,
        time.perf_counter() - t0,
    )
    return Scene(v, tris, tri_uv, tri_n, levels, b.solids, facades, rc)
