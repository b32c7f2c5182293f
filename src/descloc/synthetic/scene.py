"""The embedded synthetic scene: a textured street corner, ray cast on the CPU, exact metric truth.

:func:`generate_scene` writes ``mesh.ply``, ``scanner.ply``, ``images/{train,query}/NNNN.jpg``,
``depth/{train,query}/NNNN.png``, ``poses.csv`` and ``scene.json``. The layout is fixed;
textures, palettes, trajectory jitter and image noise come from ``SceneOptions.seed``. The parts:

- :mod:`descloc.synthetic.layout`: the world frame, the facades and objects as charts and solids;
- :mod:`descloc.synthetic.textures`, :mod:`descloc.synthetic.materials`: procedural textures;
- :mod:`descloc.synthetic.lighting`: ambient occlusion, sun and cast shadows, baked per texel;
- :mod:`descloc.synthetic.atlas`: the mesh and the shaded, mip-mapped texture atlas;
- :mod:`descloc.synthetic.raycast`: an image and a depth map from a pose;
- :mod:`descloc.synthetic.trajectory`: the train and query camera paths.

Lighting is baked once into the texture atlas, so the images and ``scanner.ply`` see the same
shading; the scanner colours are this shaded texture without image noise (what a scanner's colour
camera would record under the same sun). Rendered images get a per-image exposure gain, Gaussian
sensor noise and JPEG compression. Depth maps are the z-depth of the pixel-centre ray (COLMAP
convention: the centre of the top-left pixel is (0.5, 0.5)), in millimetres (0 = no hit).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import open3d as o3d
import pandas as pd
from numpy.typing import NDArray
from tqdm import tqdm

from descloc.synthetic.atlas import Scene, assemble
from descloc.synthetic.lighting import SUN_DIR
from descloc.synthetic.raycast import bilinear, render
from descloc.synthetic.trajectory import trajectory
from descloc.utils.io import atomic_path, write_csv, write_json

logger = logging.getLogger(__name__)

Image = NDArray[np.uint8]


@dataclass(kw_only=True)
class SceneOptions:
    """Options of the synthetic scene; the same options give identical files."""

    seed: int = 0  # all randomness (textures, trajectories, noise)
    n_train: int = 72  # train trajectory length
    n_query: int = 18  # query trajectory length
    width: int = 640
    height: int = 480
    focal: float = 525.0  # pixels
    noise_sigma: float = 2.0  # Gaussian sensor noise, grey levels (0..255)
    jpeg_quality: int = 90
    scanner_points: int = 1_000_000  # points in scanner.ply per block of street
    texels_per_m: float = 100.0  # texture resolution
    blocks: int = 1  # blocks of street: 1 is the street corner, each further one adds 32 m


def _tmp_like(path: Path) -> Path:
    return path.with_name(f".{path.stem}.tmp{path.suffix}")


def _write_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _write_point_cloud(path: Path, points: NDArray[np.float32], colours: Image) -> None:
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(np.ascontiguousarray(points, np.float32))
    pc.point.colors = o3d.core.Tensor(np.ascontiguousarray(colours, np.uint8))
    tmp = _tmp_like(path)
    if not o3d.t.io.write_point_cloud(str(tmp), pc):
        raise OSError(f"Could not write {path}")
    os.replace(tmp, path)


def _write_mesh(path: Path, scene: Scene) -> None:
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(scene.vertices)
    mesh.vertex.normals = o3d.core.Tensor(np.repeat(scene.tri_normal[::2], 4, axis=0))
    mesh.triangle.indices = o3d.core.Tensor(scene.triangles)
    tmp = _tmp_like(path)
    if not o3d.t.io.write_triangle_mesh(str(tmp), mesh):
        raise OSError(f"Could not write {path}")
    os.replace(tmp, path)


def _sample_scanner(
    scene: Scene, n: int, rng: np.random.Generator
) -> tuple[NDArray[np.float32], Image]:
    """Area-weighted uniform points on the visible surfaces with the shaded texture colour."""
    v = scene.vertices.astype(np.float64)[scene.triangles]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    pts_all, col_all, have = [], [], 0
    while have < n:
        m = int((n - have) * 1.1) + 1000
        tri = rng.choice(len(area), size=m, p=area / area.sum())
        r1, r2 = np.sqrt(rng.random(m))[:, None], rng.random(m)[:, None]
        w0, w1, w2 = 1 - r1, r1 * (1 - r2), r1 * r2
        p = w0 * v[tri, 0] + w1 * v[tri, 1] + w2 * v[tri, 2]
        keep = np.ones(m, bool)
        probe = p + 0.002 * scene.tri_normal[tri]
        for s in scene.solids:
            local = np.abs((probe - s.centre) @ s.axes.T)
            keep &= ~np.all(local < s.half - 1e-4, axis=1)
        uv = scene.tri_uv[tri]
        st = w0 * uv[:, 0] + w1 * uv[:, 1] + w2 * uv[:, 2]
        col = bilinear(
            scene.atlas[0], st[keep, 0].astype(np.float32), st[keep, 1].astype(np.float32)
        )
        pts_all.append(p[keep])
        col_all.append(col)
        have += int(keep.sum())
    pts = np.concatenate(pts_all)[:n].astype(np.float32)
    cols = np.clip(np.concatenate(col_all)[:n] + 0.5, 0, 255).astype(np.uint8)
    return pts, cols


def _check(options: SceneOptions) -> None:
    """Reject options the generator cannot honour."""
    problems = []
    if options.seed < 0:
        problems.append("seed must be >= 0")
    if options.n_train < 1 or options.n_query < 0:
        problems.append("need n_train >= 1 and n_query >= 0")
    if options.width < 2 or options.height < 2 or options.focal <= 0:
        problems.append("need width, height >= 2 and focal > 0")
    if options.noise_sigma < 0 or not 1 <= options.jpeg_quality <= 100:
        problems.append("need noise_sigma >= 0 and jpeg_quality in 1..100")
    if options.scanner_points < 1 or options.texels_per_m <= 0:
        problems.append("need scanner_points >= 1 and texels_per_m > 0")
    if options.blocks < 1:
        problems.append("need blocks >= 1")
    if problems:
        raise ValueError(f"Invalid SceneOptions ({'; '.join(problems)}): {options}")


def _shoot(scene: Scene, pose: Any, name: str, k: int, out: Path, options: SceneOptions) -> float:
    """Render, encode and write image ``k`` (``name``, at ``pose``; its noise drawn from its
    own seed, so the files do not depend on the order or the thread); returns its hit
    fraction."""
    rgb, depth = render(
        scene, pose, options.width, options.height, options.focal, options.texels_per_m
    )
    rng = np.random.default_rng([options.seed, 6, k])
    img = rgb * float(np.exp(rng.normal(0.0, 0.03)))
    img += rng.normal(0.0, options.noise_sigma, img.shape).astype(np.float32)
    u8 = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    ok, jpg = cv2.imencode(
        ".jpg",
        cv2.cvtColor(u8, cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, int(options.jpeg_quality)],
    )
    if not ok:
        raise OSError(f"JPEG encoding failed for {name}.jpg")
    _write_bytes(out / "images" / f"{name}.jpg", jpg.tobytes())
    mm = np.where(depth > 0, np.clip(np.round(depth * 1000.0), 1, 65535), 0).astype(np.uint16)
    ok, png = cv2.imencode(".png", mm)
    if not ok:
        raise OSError(f"PNG encoding failed for {name}")
    _write_bytes(out / "depth" / f"{name}.png", png.tobytes())
    return float((depth > 0).mean())


def _scene_meta(
    scene: Scene,
    options: SceneOptions,
    counters: Mapping[str, int],
    images: int,
    scanner_points: int,
    hit_fractions: list[float],
) -> dict[str, Any]:
    """scene.json: the cameras, conventions, options, extent, facades and counts."""
    w, h = options.width, options.height
    return {
        "name": "synthetic street corner",
        "units": "m",
        "width": w,
        "height": h,
        "fx": float(options.focal),
        "fy": float(options.focal),
        "cx": w / 2.0,
        "cy": h / 2.0,
        "camera_model": "PINHOLE",
        "pixel_convention": "COLMAP: centre of the top-left pixel is (0.5, 0.5)",
        "pose_convention": "world-to-camera x_cam = R x_world + t, quaternion w first",
        "depth": {
            "type": "z-depth along the optical axis",
            "format": "uint16 PNG",
            "scale_m": 0.001,
            "no_hit": 0,
        },
        "world_frame": "metres, z up, ground plane z = 0",
        "seed": options.seed,
        "options": asdict(options),
        "extent": {
            "min": scene.vertices.min(axis=0).astype(float).tolist(),
            "max": scene.vertices.max(axis=0).astype(float).tolist(),
        },
        "facades": scene.facades,
        "sun_direction": SUN_DIR.tolist(),
        "scanner_colours": "shaded texture (ambient occlusion, sun, cast shadows), no noise",
        "counts": {
            "train": counters["train"],
            "query": counters["query"],
            "images": images,
            "scanner_points": scanner_points,
            "triangles": len(scene.triangles),
        },
        "min_hit_fraction": min(hit_fractions) if hit_fractions else None,
    }


def generate_scene(out_dir: Path, options: SceneOptions, *, threads: int = 1) -> Path:
    """Render the synthetic street corner into ``out_dir`` with ``threads`` images rendered at a
    time (the files do not depend on it); returns ``out_dir``."""
    _check(options)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene = assemble(options.seed, options.texels_per_m, options.blocks)
    _write_mesh(out / "mesh.ply", scene)
    pts, cols = _sample_scanner(
        scene, options.scanner_points * options.blocks, np.random.default_rng([options.seed, 3])
    )
    _write_point_cloud(out / "scanner.ply", pts, cols)

    jobs = [
        ("train", p)
        for p in trajectory(
            np.random.default_rng([options.seed, 4]), options.n_train, False, options.blocks
        )
    ]
    jobs += [
        ("query", p)
        for p in trajectory(
            np.random.default_rng([options.seed, 5]), options.n_query, True, options.blocks
        )
    ]
    names, counters = [], {"train": 0, "query": 0}
    for split, _ in jobs:
        names.append(f"{split}/{counters[split]:04d}")
        counters[split] += 1

    def shoot(k: int) -> float:
        return _shoot(scene, jobs[k][1], names[k], k, out, options)

    # images are independent: ``threads`` of them at a time (numpy and open3d's ray casting
    # release the GIL); the files are the same for any thread count
    with ThreadPoolExecutor(max_workers=max(1, int(threads))) as pool:
        hit_fractions = list(
            tqdm(pool.map(shoot, range(len(jobs))), total=len(jobs), desc="rendering", unit="image")
        )
    rows = [
        {"image": f"{name}.jpg", "split": split, **pose.as_row()}
        for name, (split, pose) in zip(names, jobs, strict=True)
    ]
    write_csv(out / "poses.csv", pd.DataFrame(rows))
    if hit_fractions and min(hit_fractions) < 0.6:
        logger.warning(
            "synthetic scene: an image sees the scene in only %.0f%% of its pixels",
            100 * min(hit_fractions),
        )

    meta = _scene_meta(scene, options, counters, len(rows), len(pts), hit_fractions)
    write_json(out / "scene.json", meta)
    logger.info(
        "synthetic scene: %d images, %d scanner points -> %s (%.1f s)",
        len(rows),
        len(pts),
        out,
        time.perf_counter() - t0,
    )
    return out
