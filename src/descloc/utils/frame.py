"""The local frame: a scan in survey coordinates (a projected system's easting and northing,
millions of metres from its origin) kept to its own precision.

At 5.4 million metres a float32 resolves 0.5 m, and much of the pipeline (PLY files, open3d,
the 3D features, the forest's inputs, WebGL) holds coordinates in float32. So, as survey
software does (LAS offsets, a "global shift"), ingestion chooses a local origin, the
**frame offset** ``o`` (:func:`choose_offset`: the scan's centre rounded to a round number,
per axis, and 0 on any axis whose coordinates are small enough), records it in
``dataset.json`` (``frame_offset``), and writes the dataset in the local frame::

    x_local = x_user - o        (points, camera centres)
    t_local = t_user + R o      (world-to-camera translations, x_cam = R x + t)

Every step between ingestion and the outputs works in the local frame. Wherever a coordinate
leaves the project (``poses.csv``, ``alignment.json``, ``descloc localize``, the 3D view), the
offset is added back in float64 (:func:`points_to_user`; poses:
:func:`descloc.localization.results.to_user_frame`), which at
10^7 m resolves 2 nm. docs/conventions.md#the-local-frame has the rules.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from descloc.errors import InputError
from descloc.utils.geometry import Pose

Array = NDArray[np.float64]

# An axis whose coordinates all lie within +-LOCAL_LIMIT needs no offset: a float32 resolves
# 0.06 mm there. Beyond it, the offset is the centre rounded to a multiple of OFFSET_STEP (a
# number a user recognises in their survey), so local coordinates stay within the scan's half
# extent plus OFFSET_STEP / 2.
LOCAL_LIMIT = 1000.0
OFFSET_STEP = 100.0
# a float32 resolves 4 mm at 10^5 m: the most any local coordinate may reach in float32
FLOAT32_LIMIT = 1e5
ZERO = (0.0, 0.0, 0.0)


def choose_offset(points: ArrayLike) -> Array:
    """The frame offset for ``points`` (N, 3) in float64: per axis, 0 where every coordinate
    lies within +-:data:`LOCAL_LIMIT`, else the centre of the points' bounding box rounded to
    a multiple of :data:`OFFSET_STEP`. No points: 0."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return np.zeros(3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    far = np.maximum(np.abs(lo), np.abs(hi)) > LOCAL_LIMIT
    centre = np.round((lo + hi) / 2.0 / OFFSET_STEP) * OFFSET_STEP
    return np.where(far, centre, 0.0) + 0.0  # + 0.0: no -0.0 in dataset.json


def offset_of(meta: Mapping[str, Any]) -> Array:
    """The frame offset recorded in a ``dataset.json`` (``frame_offset``; 0 where a dataset
    ingested before it existed does not say)."""
    value = meta.get("frame_offset", ZERO)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.full(1, np.nan)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise InputError(f"dataset.json: frame_offset must be three finite numbers, got {value!r}")
    return arr


def pose_to_local(pose: Pose, offset: ArrayLike) -> Pose:
    """A world-to-camera pose of the user's frame in the local frame (``t + R o``)."""
    o = np.asarray(offset, dtype=np.float64)
    return Pose(pose.R, pose.t + pose.R @ o)


def as_float32_local(points: ArrayLike, what: str) -> NDArray[np.float32]:
    """``points`` as float32, for what stores or draws the local frame in float32 (3D
    keypoints, WebGL); a ValueError where a coordinate exceeds :data:`FLOAT32_LIMIT`, which
    only coordinates that skipped the frame offset can (a bug, not an input problem)."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.size and np.nanmax(np.abs(arr)) > FLOAT32_LIMIT:
        raise ValueError(
            f"{what}: coordinates up to {np.nanmax(np.abs(arr)):.6g}, beyond float32's "
            f"{FLOAT32_LIMIT:g} (4 mm resolution): not in the local frame"
        )
    return arr.astype(np.float32)


def points_to_user(points: ArrayLike, offset: ArrayLike) -> Array:
    """Local points (N, 3) in the user's frame, in float64."""
    return np.asarray(points, dtype=np.float64) + np.asarray(offset, dtype=np.float64)


def points_to_local(points: ArrayLike, offset: ArrayLike) -> Array:
    """User points (N, 3) in the local frame, in float64."""
    return np.asarray(points, dtype=np.float64) - np.asarray(offset, dtype=np.float64)


__all__ = [
    "FLOAT32_LIMIT",
    "LOCAL_LIMIT",
    "OFFSET_STEP",
    "as_float32_local",
    "choose_offset",
    "offset_of",
    "points_to_local",
    "points_to_user",
    "pose_to_local",
]
