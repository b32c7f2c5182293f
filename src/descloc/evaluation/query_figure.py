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


# what the figure's marks are, written under it (the legend) and in the caption
MATCH_LEGEND = (
    "green: a query SIFT keypoint of an inlier 2D-3D match (RANSAC inlier of the estimated pose)",
    "red: the map's 3D keypoint it matched, projected with the estimated pose",
    "yellow: joins the two (the reprojection error)",
)
RENDER_CAPTION = (
    "Render: the coloured map points seen from the estimated pose (point splatting with a "
    "z-buffer, the camera's intrinsics); white: no map point there."
)
REFINED_CAPTION = " Third column: the same from the refined pose (render and match)."


def localization_figure_of(items: list[dict], *, title: str = ""):
    """One row per query: the query image with its inlier matches (green: 2D keypoint, red:
    its 3D keypoint projected with the estimated pose, joined in yellow), the map rendered
    from the estimated pose and, where the items have ``render_refined``, from the refined
    pose. Below the rows, a last axes (label "legend") holds a legend (:data:`MATCH_LEGEND`) that
    says what the marks are and a caption (its text, :data:`RENDER_CAPTION`) that says what
    the renders are.
    ``items``: dicts with image (H, W, 3), render (H, W, 3), points2D, projected (I, 2) in
    COLMAP pixels, name, caption, and optionally render_refined, caption_refined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    n = len(items)
    cols = 3 if any("render_refined" in it for it in items) else 2
    rows = max(n, 1)
    fig = plt.figure(figsize=(5 * cols, 3.8 * rows + 0.9))
    gs = fig.add_gridspec(rows + 1, cols, height_ratios=[3.8] * rows + [0.9])
    axes = [[fig.add_subplot(gs[r, c]) for c in range(cols)] for r in range(rows)]
    foot = fig.add_subplot(gs[rows, :], label="legend")  # legend and caption, full width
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
    dot = {"ls": "none", "marker": "o", "markersize": 5, "markeredgewidth": 0}
    handles = [
        Line2D([], [], color="lime", **dot),
        Line2D([], [], color="red", **dot),
        Line2D([], [], color="yellow", lw=1.5),
    ]
    foot.set_axis_off()
    foot.legend(handles, MATCH_LEGEND, loc="upper center", ncol=1 if cols == 2 else 3,
                fontsize=8, frameon=False)  # fmt: skip
    foot.text(0.5, 0.0, RENDER_CAPTION + (REFINED_CAPTION if cols == 3 else ""),
              ha="center", va="bottom", fontsize=8, transform=foot.transAxes)  # fmt: skip
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


__all__ = [
    "MATCH_LEGEND",
    "RENDER_CAPTION",
    "localization_figure",
    "localization_figure_of",
    "render_points",
]
