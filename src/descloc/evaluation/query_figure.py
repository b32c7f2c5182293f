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
    its 3D keypoint projected with the estimated pose, joined), the map rendered from the
    estimated pose and, where the items have ``render_refined``, from the refined pose.
    ``items``: dicts with image (H, W, 3), render (H, W, 3), points2D, projected (I, 2) in
    COLMAP pixels, name, caption, and optionally render_refined, caption_refined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(items)
    cols = 3 if any("render_refined" in it for it in items) else 2
    fig, axes = plt.subplots(max(n, 1), cols, figsize=(5 * cols, 3.8 * max(n, 1)), squeeze=False)
    for row, it in zip(axes, items, strict=False):
        a, b = row[0], row[1]
        a.imshow(it["image"])
        p, q = it["points2D"], it["projected"]
        for (x0, y0), (x1, y1) in zip(p - 0.5, q - 0.5, strict=True):  # COLMAP -> pixel index
            a.plot([x0, x1], [y0, y1], color="yellow", lw=0.6)
        a.scatter(p[:, 0] - 0.5, p[:, 1] - 0.5, s=6, c="lime", linewidths=0)
        a.scatter(q[:, 0] - 0.5, q[:, 1] - 0.5, s=6, c="red", linewidths=0)
        a.set_title(f"{it['name']}: {len(p)} inlier 2D-3D matches", fontsize=9)
        b.imshow(it["render"])
        b.set_title(it.get("caption", "map rendered from the estimated pose"), fontsize=9)
        if cols == 3 and "render_refined" in it:
            row[2].imshow(it["render_refined"])
            row[2].set_title(it.get("caption_refined", "... from the refined pose"), fontsize=9)
        for ax in row:
            ax.set_axis_off()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


__all__ = [
    "localization_figure",
    "localization_figure_of",
    "render_points",
]
