"""The localization figure's renderer: projection in COLMAP pixels and the z-buffer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap

from descloc.figure import localization_figure, render_points
from descloc.geometry import Pose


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


def test_figure_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    item = {
        "name": "q.jpg",
        "image": rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
        "render": np.full((48, 64, 3), 200, np.uint8),
        "points2D": rng.uniform(0, 48, (20, 2)),
        "projected": rng.uniform(0, 48, (20, 2)),
    }
    out = localization_figure([item, item], tmp_path / "fig.png", title="t")
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 3000
