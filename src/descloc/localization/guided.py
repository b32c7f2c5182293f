"""Guided matching of a photo's SIFT against 3D points with known descriptors, from a pose near
the photo's (docs/method.md, section 3b, step 8).

The points are the SfM model's, each with the descriptors of its train observations
(:class:`IndexedPoints`, from the SfM baseline's index). Projected by the current pose, an
observation is a candidate of a query keypoint when its point lands within ``radius`` pixels of
it; the keypoint matches the candidate of the nearest descriptor (RootSIFT, L2) when Lowe's
ratio against the nearest candidate *of another point* passes, and each point keeps the query
keypoint that matched it best. Unlike the SfM baseline's unguided search, a descriptor needs
to be unambiguous only among the points near where it should be.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from descloc.matching.shortlist import root_sift
from descloc.utils.geometry import Pose

_BLOCK = 65536  # descriptor rows normalised at a time


@dataclass(frozen=True)
class IndexedPoints:
    """3D points and the descriptors they were seen with: ``points3D`` (M, 3) float64 in the
    local frame, ``point_of`` (N,) the point row of each observation, ``descriptors`` (N, 128)
    its SIFT (any scale: they are RootSIFT-normalised here)."""

    points3D: NDArray[np.float64]
    point_of: NDArray[np.int64]
    descriptors: NDArray[np.float32]

    def __post_init__(self) -> None:
        pts = np.asarray(self.points3D, dtype=np.float64).reshape(-1, 3)
        of = np.asarray(self.point_of, dtype=np.int64).reshape(-1)
        desc = np.asarray(self.descriptors)
        if desc.ndim != 2 or desc.shape[0] != of.size:
            raise ValueError(f"{desc.shape} descriptors for {of.size} observations")
        if of.size and (of.min() < 0 or of.max() >= len(pts)):
            raise ValueError("point_of indexes outside points3D")
        if not np.isfinite(pts).all():
            raise ValueError("points3D holds non-finite coordinates")
        rows = np.empty(desc.shape, dtype=np.float32)  # RootSIFT, in blocks: one copy at most
        for i in range(0, len(desc), _BLOCK):
            rows[i : i + _BLOCK] = root_sift(desc[i : i + _BLOCK])
        object.__setattr__(self, "points3D", pts)
        object.__setattr__(self, "point_of", of)
        object.__setattr__(self, "descriptors", rows)


def guided_point_matches(
    points2D: NDArray[np.floating],
    descriptors: NDArray,
    K: NDArray[np.float64],
    size: tuple[int, int],
    cam_from_world: Pose,
    indexed: IndexedPoints,
    *,
    radius: float,
    ratio: float,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Matches of the query keypoints ``points2D`` (Q, 2) undistorted pixels of the pinhole
    ``K``, image ``size`` (width, height), SIFT ``descriptors`` (Q, 128), to the points of
    ``indexed`` projected by ``cam_from_world``: (query indices, point rows, scores
    1 - d1/d2), at most one query keypoint per point. A keypoint whose candidates are all of
    one point passes the ratio test (score 1)."""
    empty = np.zeros(0, np.int64)
    pts = indexed.points3D
    cam = pts @ cam_from_world.R.T + cam_from_world.t  # float64: the local frame's metres
    z = cam[:, 2]
    front = z > 0
    uv = np.full((len(pts), 2), np.nan)
    uv[front] = cam[front, :2] / z[front, None] @ K[:2, :2].T + K[:2, 2]
    width, height = size
    seen = front & (uv[:, 0] > -radius) & (uv[:, 1] > -radius)
    seen &= (uv[:, 0] < width + radius) & (uv[:, 1] < height + radius)
    obs = np.flatnonzero(seen[indexed.point_of])  # the observations of points in view
    if obs.size == 0 or len(points2D) == 0:
        return empty, empty, np.zeros(0)
    near = cKDTree(uv[indexed.point_of[obs]]).query_ball_point(np.asarray(points2D), radius)
    counts = np.fromiter((len(c) for c in near), dtype=np.int64, count=len(near))
    if counts.sum() == 0:
        return empty, empty, np.zeros(0)
    q = np.repeat(np.arange(len(near)), counts)
    o = obs[np.concatenate([np.asarray(c, dtype=np.int64) for c in near if c])]
    query = root_sift(np.asarray(descriptors)).astype(np.float32)
    # RootSIFT rows have unit length: |a - b|^2 = 2 - 2 a.b (a dot product: 20x faster here)
    dot = np.einsum("ij,ij->i", indexed.descriptors[o], query[q])
    dist = np.sqrt(np.maximum(2.0 - 2.0 * dot.astype(np.float64), 0.0))
    order = np.lexsort((dist, q))  # by query keypoint, nearest first
    q, o, dist = q[order], o[order], dist[order]
    start = np.flatnonzero(np.r_[True, q[1:] != q[:-1]])
    best_point = indexed.point_of[o[start]]
    group = np.repeat(np.arange(start.size), np.diff(np.r_[start, q.size]))
    other = np.where(indexed.point_of[o] != best_point[group], dist, np.inf)
    second = np.minimum.reduceat(other, start)
    d1 = dist[start]
    ok = d1 < ratio * second  # inf (no other point near) passes
    score = np.where(np.isfinite(second), 1.0 - d1 / np.maximum(second, 1e-12), 1.0)
    qi, pi, score = q[start][ok], best_point[ok], score[ok]
    # one query keypoint per point: the best-scoring
    keep = np.lexsort((-score, pi))
    first = keep[np.r_[True, pi[keep][1:] != pi[keep][:-1]]]
    first.sort()
    return qi[first].astype(np.int64), pi[first].astype(np.int64), score[first]


__all__ = ["IndexedPoints", "guided_point_matches"]
