"""The camera paths along the street corner.

A path runs parallel to facade A towards the corner, round it on a quarter circle, then parallel
to facade B, the camera looking at the facades; train and query paths differ in distance,
height and heading, and every pose gets a small random jitter. With further blocks of street
the paths start that much further along facade A's line, so the photos spread over the whole
street at the density the given counts make.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from descloc.synthetic.layout import BLOCK_LENGTH, UP, unit
from descloc.utils.geometry import Pose

Array = NDArray[np.float64]


def _corner_path(
    frac: float, d: float, r: float, x_end: float, y_end: float
) -> tuple[Array, Array]:
    """A point at ``frac`` of the path at offset d from facade A (from x = x_end towards the
    corner), round the corner on an arc of radius r, then at offset d from facade B up to
    y = y_end; returns the (x, y) position and the horizontal direction towards the walls."""
    l1 = x_end - (d + r)
    la = np.pi * r / 2
    l2 = y_end - (d + r)
    s = frac * (l1 + la + l2)
    if s < l1:
        return np.array([x_end - s, d]), np.array([0.0, -1.0])
    if s < l1 + la:
        phi = -np.pi / 2 - (s - l1) / r
        direction = np.array([np.cos(phi), np.sin(phi)])
        return np.array([d + r, d + r]) + r * direction, direction
    return np.array([d, d + r + (s - l1 - la)]), np.array([-1.0, 0.0])


def _look(center: Array, yaw_dir: Array, pitch: float) -> Pose:
    """World-to-camera pose looking along a horizontal direction, pitched up by ``pitch``."""
    fwd = np.array([np.cos(pitch) * yaw_dir[0], np.cos(pitch) * yaw_dir[1], np.sin(pitch)])
    right = unit(np.cross(fwd, UP))
    down = np.cross(fwd, right)
    return Pose.from_center(np.stack([right, down, fwd]), center)


def _rotate(v: Array, angle: float) -> Array:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def trajectory(rng: np.random.Generator, n: int, query: bool, blocks: int = 1) -> list[Pose]:
    """Train: 8 m from the facades at 1.6 m, looking at them. Query: from 6.5 m to 11 m away,
    from 2.6 m down to 1.1 m high, turned 10 degrees towards the direction of travel. Both
    start ``blocks`` - 1 blocks further along facade A's line."""
    extra = BLOCK_LENGTH * (blocks - 1)
    poses = []
    for i in range(n):
        frac = (i + 0.5) / n
        if query:
            d, r, z = 6.5 + 4.5 * frac, 3.0, 2.6 - 1.5 * frac
            xy, look = _corner_path(frac, d, r, 24.0 + extra, 16.5)
            yaw, pitch = np.radians(-10.0), np.radians(9.0)
        else:
            d, r, z = 8.0, 4.0, 1.6
            xy, look = _corner_path(frac, d, r, 26.0 + extra, 17.0)
            yaw, pitch = 0.0, np.radians(5.0)
        yaw += np.radians(rng.normal(0, 2.0))
        pitch += np.radians(rng.normal(0, 1.5))
        pos = np.array([xy[0], xy[1], z]) + rng.normal(0, [0.1, 0.1, 0.05])
        poses.append(_look(pos, _rotate(look, yaw), pitch))
    return poses
