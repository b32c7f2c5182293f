"""The localization figure: the renderer (projection in COLMAP pixels, z-buffer), the figure's
content (images, inliers and projections where they belong) and its rows built from the
stage's files (tests/steps/test_localization_figure.py)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pycolmap

from descloc.evaluation.query_figure import (
    MATCH_LEGEND,
    localization_figure,
    localization_figure_of,
    render_points,
)
from descloc.utils.geometry import Pose


def test_render_points_projects_and_keeps_the_nearest() -> None:
    cam = pycolmap.Camera(model="PINHOLE", width=64, height=48, params=[50, 50, 32, 24])
    pose = Pose.from_center(np.eye(3), np.zeros(3))
    pts = np.array([[0.0, 0, 5], [0.0, 0, 2], [1.0, 0.5, 10]])  # two on the axis: 2 m wins
    cols = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    img = render_points(pts, cols, pose, cam, radius=0)
    assert img.shape == (48, 64, 3)
    assert tuple(img[24, 32]) == (0, 255, 0)  # principal point (32, 24) -> pixel (24, 32)
    u, v = 50 * 1.0 / 10 + 32, 50 * 0.5 / 10 + 24  # 37, 26.5 -> pixel row 26, column 37
    assert tuple(img[int(v), int(u)]) == (0, 0, 255)
    assert (img == 255).all(axis=2).sum() == 64 * 48 - 2  # background elsewhere
    behind = render_points(np.array([[0.0, 0, -3]]), cols[:1], pose, cam)
    assert (behind == 255).all()


def test_figure_draws_the_items(tmp_path: Path) -> None:
    """Each row shows the query image with its 2D inliers (lime) and their projections (red)
    at the given pixels (COLMAP pixel centres -> image indices: -0.5), and the render; a
    legend and a caption below the rows say what the marks and the renders are."""
    rng = np.random.default_rng(0)
    items = [
        {
            "name": f"q{k}.jpg",
            "image": rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
            "render": np.full((48, 64, 3), 50 * k, np.uint8),
            "points2D": rng.uniform(0, 48, (20 + k, 2)),
            "projected": rng.uniform(0, 48, (20 + k, 2)),
            "caption": f"render {k}",
        }
        for k in range(2)
    ]
    fig = localization_figure_of(items, title="t")
    *axes, foot = fig.axes
    assert len(axes) == 4 and foot.get_label() == "legend"
    for k, it in enumerate(items):
        a, b = axes[2 * k], axes[2 * k + 1]
        np.testing.assert_array_equal(a.get_images()[0].get_array(), it["image"])
        np.testing.assert_array_equal(b.get_images()[0].get_array(), it["render"])
        lime, red = a.collections
        np.testing.assert_allclose(lime.get_offsets(), it["points2D"] - 0.5)
        np.testing.assert_allclose(red.get_offsets(), it["projected"] - 0.5)
        assert len(a.get_lines()) == len(it["points2D"])  # one joining line per match
        assert a.get_title() == f"q{k}.jpg: {20 + k} inlier 2D-3D matches"
        assert b.get_title() == f"render {k}"
    # the figure says what its marks and its renders are
    legend = [t.get_text() for t in foot.get_legend().get_texts()]
    assert legend == list(MATCH_LEGEND)
    green, red, yellow = legend
    assert green.startswith("green: a query SIFT keypoint of an inlier 2D-3D match")
    assert red.startswith("red: the map's 3D keypoint it matched, projected with the estimated")
    assert yellow.startswith("yellow:")
    colours = [h.get_color() for h in foot.get_legend().legend_handles]
    assert colours == ["lime", "red", "yellow"]  # the legend's marks are the drawn ones
    (caption,) = [t.get_text() for t in foot.texts]
    assert caption.startswith("Render: the coloured map points seen from the estimated pose")
    assert "refined" not in caption  # two columns
    plt.close(fig)
    items[0]["render_refined"] = items[0]["render"]
    fig = localization_figure_of(items)
    assert "Third column: the same from the refined pose" in fig.axes[-1].texts[0].get_text()
    plt.close(fig)
    out = localization_figure(items, tmp_path / "fig.png", title="t")
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 3000
