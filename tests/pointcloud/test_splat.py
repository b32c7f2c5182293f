"""The splat renderer: no holes on a surface sampled at its spacing, the nearest surface wins
(an occluder hides what is behind it and does not bleed past its splat radius), and the depth
is the visible surface's, not the nearest splat's (which is biased towards the camera)."""

from __future__ import annotations

import numpy as np
import pycolmap

from descloc.pointcloud.splat import render_splats
from descloc.utils.geometry import Pose

CAMERA = pycolmap.Camera(model="PINHOLE", width=160, height=120, params=[150, 150, 80, 60])


def _plane(z0: float, slope: float, half: float, step: float, rng: np.random.Generator):
    """Points on z = z0 + slope * x over [-half, half]^2, jittered grid of ``step``."""
    g = np.arange(-half, half, step)
    x, y = np.meshgrid(g, g)
    x = x.ravel() + rng.uniform(-0.3, 0.3, x.size) * step
    y = y.ravel() + rng.uniform(-0.3, 0.3, y.size) * step
    return np.c_[x, y, z0 + slope * x]


def test_plane_without_holes_and_with_its_own_depth() -> None:
    rng = np.random.default_rng(0)
    step = 0.02
    pts = _plane(5.0, 0.5, 6.0, step, rng)
    colors = np.full((len(pts), 3), 200, np.uint8)
    img, depth = render_splats(pts, colors, CAMERA, Pose(np.eye(3), np.zeros(3)), spacing=step)
    assert np.isfinite(depth).all() and (img == 200).all()
    # the depth along the optical axis of the plane z = 5 + 0.5 x through each pixel centre
    u, v = np.meshgrid(np.arange(160) + 0.5, np.arange(120) + 0.5)
    xn = (u - 80) / 150
    expected = 5.0 / (1 - 0.5 * xn)
    err = np.abs(depth - expected) / expected
    assert np.median(err) < 0.001 and err.max() < 0.005
    # the nearest splat's depth alone is biased towards the camera on this slanted plane
    _, nearest = render_splats(pts, colors, CAMERA, Pose(np.eye(3), np.zeros(3)), spacing=step,
                               blend=None)  # fmt: skip
    assert np.median(expected - nearest) > 5 * np.median(np.abs(depth - expected))


def test_occluder_wins_and_does_not_bleed() -> None:
    rng = np.random.default_rng(1)
    step = 0.02
    back = _plane(5.0, 0.0, 3.0, step, rng)
    front = _plane(3.0, 0.0, 0.3, step * 0.6, rng)  # a 0.6 m square at 3 m, centred
    pts = np.r_[back, front]
    colors = np.r_[np.full((len(back), 3), 50, np.uint8), np.full((len(front), 3), 250, np.uint8)]
    img, depth = render_splats(pts, colors, CAMERA, Pose(np.eye(3), np.zeros(3)), spacing=step)
    # the square spans |x| < 0.3 / 3 * 150 = 15 px around the centre (80, 60)
    assert (img[55:65, 75:85] == 250).all() and np.allclose(depth[55:65, 75:85], 3.0, rtol=1e-3)
    assert (img[:, :55] == 50).all() and np.allclose(depth[:, :55], 5.0, rtol=1e-3)
    # the splats of the square reach at most their radius past its silhouette
    radius = 8.0
    assert (img[60, : int(80 - 15 - radius)] == 50).all()


def test_small_splats_with_filled_holes_keep_colour_and_depth() -> None:
    rng = np.random.default_rng(2)
    step = 0.02
    pts = _plane(5.0, 0.5, 6.0, step, rng)
    colors = np.full((len(pts), 3), 120, np.uint8)
    pose = Pose(np.eye(3), np.zeros(3))
    _, holes = render_splats(pts, colors, CAMERA, pose, spacing=step, scale=1.0)
    img, depth = render_splats(pts, colors, CAMERA, pose, spacing=step, scale=1.0, fill=3.0)
    assert (~np.isfinite(holes)).mean() > 0.01  # these splats alone leave holes ...
    assert np.isfinite(depth).all() and (img == 120).all()  # ... that the fill closes
    u = np.arange(160) + 0.5
    expected = 5.0 / (1 - 0.5 * (u - 80) / 150)
    err = np.abs(depth - expected[None, :]) / expected[None, :]
    assert np.median(err) < 0.002
