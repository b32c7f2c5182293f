"""The paper's localization figure (its figure 1): for a few queries, the query image beside
the map rendered from the estimated pose (point splatting with a z-buffer, on the CPU), with
the inlier 2D-3D matches drawn on the image."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap

from descloc.utils.geometry import Pose
from descloc.utils.io import atomic_path


def render_points(
    points: np.ndarray,
    colors: np.ndarray,
    pose: Pose,
    camera: pycolmap.Camera,
    *,
    radius: int = 1,
    background: int = 255,
) -> np.ndarray:
    """(H, W, 3) uint8 view of a coloured cloud from ``pose``: every point is a square of side
    2 radius + 1 pixels, the nearest point wins (z-buffer)."""
    w, h = int(camera.width), int(camera.height)
    pc = (pose.R @ np.asarray(points, dtype=np.float64).T).T + pose.t
    front = pc[:, 2] > 1e-6
    pc, col = pc[front], np.asarray(colors)[front]
    img = np.full((h, w, 3), background, dtype=np.uint8)
    if pc.shape[0] == 0:
        return img
    uv = np.asarray(camera.img_from_cam(pc)).reshape(-1, 2)
    depth = pc[:, 2]
    ok = np.isfinite(uv).all(axis=1)
    uv, depth, col = uv[ok], depth[ok], col[ok]
    zbuf = np.full((h, w), np.inf)
    index = np.full((h, w), -1, dtype=np.int64)
    base = np.floor(uv).astype(np.int64)  # COLMAP pixels: pixel (i, j) spans [i, i+1)
    ids = np.arange(len(depth))
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            x, y = base[:, 0] + dx, base[:, 1] + dy
            inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            xi, yi, di, ii = x[inside], y[inside], depth[inside], ids[inside]
            flat = yi * w + xi
            # nearest per pixel: sort by (pixel, depth) and keep each pixel's first
            order = np.lexsort((di, flat))
            flat, di, ii = flat[order], di[order], ii[order]
            first = np.r_[True, flat[1:] != flat[:-1]]
            flat, di, ii = flat[first], di[first], ii[first]
            zb = zbuf.reshape(-1)
            nearer = di < zb[flat]
            zb[flat[nearer]] = di[nearer]
            index.reshape(-1)[flat[nearer]] = ii[nearer]
    hit = index >= 0
    img[hit] = col[index[hit]]
    return img


def localization_figure(
    items: list[dict],
    out: Path,
    *,
    title: str = "",
) -> Path:
    """:func:`localization_figure_of` saved as PNG."""
    import matplotlib.pyplot as plt

    fig = localization_figure_of(items, title=title)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return Path(out)


def localization_figure_of(items: list[dict], *, title: str = ""):
    """One row per query: the query image with its inlier matches (green: 2D keypoint, red:
    its 3D keypoint projected with the estimated pose, joined), and the map rendered from the
    estimated pose. ``items``: dicts with image (H, W, 3), render (H, W, 3), points2D,
    projected (I, 2) in COLMAP pixels, name, caption."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(items)
    fig, axes = plt.subplots(max(n, 1), 2, figsize=(10, 3.8 * max(n, 1)), squeeze=False)
    for row, it in zip(axes, items, strict=False):
        a, b = row
        a.imshow(it["image"])
        p, q = it["points2D"], it["projected"]
        for (x0, y0), (x1, y1) in zip(p - 0.5, q - 0.5, strict=True):  # COLMAP -> pixel index
            a.plot([x0, x1], [y0, y1], color="yellow", lw=0.6)
        a.scatter(p[:, 0] - 0.5, p[:, 1] - 0.5, s=6, c="lime", linewidths=0)
        a.scatter(q[:, 0] - 0.5, q[:, 1] - 0.5, s=6, c="red", linewidths=0)
        a.set_title(f"{it['name']}: {len(p)} inlier 2D-3D matches", fontsize=9)
        b.imshow(it["render"])
        b.set_title(it.get("caption", "map rendered from the estimated pose"), fontsize=9)
        for ax in row:
            ax.set_axis_off()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def run_figure(
    *,
    cameras: Path,
    meta: Path,
    images: Path,
    model_dir: Path,
    map_path: Path,
    poses_csv: Path,
    inlier_files: list[Path],
    errors_csv: Path,
    out: Path,
    max_queries: int = 3,
) -> Path:
    """The stage: :func:`figure_items` drawn by :func:`localization_figure` into ``out``."""
    from descloc.datasets.base import read_meta

    items = figure_items(
        cameras=cameras,
        meta=meta,
        images=images,
        model_dir=model_dir,
        map_path=map_path,
        poses_csv=poses_csv,
        inlier_files=inlier_files,
        errors_csv=errors_csv,
        max_queries=max_queries,
    )
    name = read_meta(Path(meta))["name"]
    return localization_figure(items, Path(out), title=f"Descriptor-Matcher: {name}")


def figure_items(
    *,
    cameras: Path,
    meta: Path,
    images: Path,
    model_dir: Path,
    map_path: Path,
    poses_csv: Path,
    inlier_files: list[Path],
    errors_csv: Path,
    max_queries: int = 3,
) -> list[dict]:
    """The rows of the figure: the first ``max_queries`` registered queries of the
    Descriptor-Matcher (by name) with inlier matches, each with its errors from
    ``errors_csv``; intrinsics from ``cameras`` where ``meta`` says the dataset has them,
    else from the SfM model in ``model_dir``."""
    import pandas as pd
    from PIL import Image

    from descloc.datasets.base import has_file, read_cameras, read_meta
    from descloc.evaluation.error_plots import registered_poses
    from descloc.localization.localizers import is_registered, query_camera, read_inliers
    from descloc.pointcloud.cloud import read_point_cloud

    info = read_meta(Path(meta))
    cloud = read_point_cloud(Path(map_path))
    colors = cloud.colors if cloud.colors is not None else np.full((len(cloud), 3), 90, np.uint8)
    poses = registered_poses(Path(poses_csv))
    inliers = read_inliers([Path(p) for p in inlier_files])
    cams = read_cameras(Path(cameras)) if has_file(info, "cameras") else None
    model = None if cams is not None else pycolmap.Reconstruction(str(model_dir))
    e = pd.read_csv(errors_csv, dtype={"image": str})
    e = e[(e.method == "descriptor_matcher") & e.registered.map(is_registered)]
    errors = {r.image: (r.position_error, r.rotation_error_deg) for r in e.itertuples()}
    unit = info.get("units", "model units")
    items = []
    for name in sorted(set(poses) & set(inliers))[:max_queries]:
        camera = query_camera(name, cams, model)
        pose = poses[name]
        p2d, p3d = inliers[name]
        pc = (pose.R @ p3d.T).T + pose.t
        img = np.asarray(Image.open(Path(images) / name).convert("RGB"))
        caption = "map rendered from the estimated pose"
        if name in errors:
            pe, re = errors[name]
            caption += f" (error {pe:.3g} {unit}, {re:.2f} deg)"
        items.append(
            {
                "name": name,
                "image": img,
                "render": render_points(cloud.points, colors, pose, camera),
                "points2D": np.asarray(p2d, dtype=np.float64),
                "projected": camera.img_from_cam(pc),
                "caption": caption,
            }
        )
    return items


__all__ = [
    "figure_items",
    "localization_figure",
    "localization_figure_of",
    "render_points",
    "run_figure",
]
