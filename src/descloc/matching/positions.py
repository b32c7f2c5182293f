"""Where a 3D keypoint is: its position triangulated from the train photos' observations that
ζ-matching paired it with (docs/method.md, step 7), instead of the dense cloud's point.

A 3D SIFT keypoint is a point of the dense cloud: noisy, spaced by h, and not the point its 2D
SIFT partners saw. Its positive training pairs are observations, in train photos with known
poses, of the sparse points within α of it; :func:`triangulate_keypoints` finds, per keypoint,
the position that most of them agree on (a robust multi-view triangulation) and keeps it where
its reprojection error and ray angles say it is well constrained, else the cloud's point.

Robust: the hypotheses of a keypoint are the sparse points it paired with (each already
triangulated by the bundle adjustment); the one whose position reprojects within
``max_error_px`` into the most of the keypoint's observations wins, and the linear
least-squares triangulation of those inliers (solved about the cloud's point, so that world
coordinates far from the origin keep their precision) is re-collected and re-solved twice."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pycolmap


@dataclass(frozen=True, kw_only=True)
class TriangulationOptions:
    """When a keypoint's triangulated position is kept (train_pairs.triangulation_*)."""

    max_error_px: float = 2.0  # an observation is an inlier within this reprojection error
    min_angle_deg: float = 2.0  # the inliers' rays must span at least this angle
    min_photos: int = 2  # inliers from at least this many train photos

    def __post_init__(self) -> None:
        if not self.max_error_px > 0:
            raise ValueError("train_pairs.triangulation_max_error_px must be > 0")
        if not self.min_angle_deg >= 0:
            raise ValueError("train_pairs.triangulation_min_angle_deg must be >= 0")
        if self.min_photos < 2:
            raise ValueError("train_pairs.triangulation_min_photos must be >= 2")


@dataclass(frozen=True)
class Observations:
    """The positives of ζ-matching, one row each: keypoint, photo, pixel, the sparse point's
    row (into ``sparse_xyz``) they observe."""

    keypoint: np.ndarray  # (P,) int64, index into the map's keypoints
    image: np.ndarray  # (P,) int, index into ``image_names``
    points2D: np.ndarray  # (P, 2) float64 pixels (COLMAP convention)
    sparse_row: np.ndarray  # (P,) int64 row into sparse_xyz
    sparse_xyz: np.ndarray  # (M, 3) float64 sparse points
    image_names: list[str]


def _views(rec: pycolmap.Reconstruction, obs: Observations) -> tuple[np.ndarray, ...]:
    """Per observation: its normalised image coordinates (undistorted, (P, 2)), its photo's
    rotation (P, 3, 3) and translation (P, 3) (cam_from_world), and focal length (P,)."""
    by_name = {im.name: im for im in rec.images.values()}
    n = obs.image.size
    xy = np.zeros((n, 2))
    Rs, ts, focal = np.zeros((len(obs.image_names), 3, 3)), np.zeros((len(obs.image_names), 3)), []
    for i, name in enumerate(obs.image_names):
        im = by_name[name]
        cam = rec.cameras[im.camera_id]
        pose = im.cam_from_world()
        Rs[i], ts[i] = pose.rotation.matrix(), pose.translation
        focal.append(float(np.mean([cam.focal_length_x, cam.focal_length_y])))
        sel = np.flatnonzero(obs.image == i)
        if sel.size:
            xy[sel] = np.asarray(cam.cam_from_img(obs.points2D[sel]))[:, :2]
    return xy, Rs[obs.image], ts[obs.image], np.asarray(focal)[obs.image]


def _errors_px(X: np.ndarray, xy: np.ndarray, R: np.ndarray, t: np.ndarray,
               f: np.ndarray) -> np.ndarray:  # fmt: skip
    """Reprojection errors (pixels, by the photo's focal length) of points X (P, 3) in the
    observations; behind the camera: infinite."""
    pc = np.einsum("pij,pj->pi", R, X) + t
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.linalg.norm(pc[:, :2] / pc[:, 2:] - xy, axis=1) * f
    return np.where(pc[:, 2] > 0, e, np.inf)


def _solve(kp: np.ndarray, origin: np.ndarray, xy: np.ndarray, R: np.ndarray, t: np.ndarray,
           use: np.ndarray, count: int) -> np.ndarray:  # fmt: skip
    """The linear least-squares triangulation of each keypoint's observations ``use``, about
    its ``origin``: per observation (x r3 - r1) d = x (r3 . o + t3) - (r1 . o + t1) and the
    same for y, the normal equations summed per keypoint and solved (NaN where singular)."""
    A = np.zeros((count, 3, 3))
    b = np.zeros((count, 3))
    o = origin[kp]
    for c in (0, 1):
        row = xy[:, c : c + 1] * R[:, 2] - R[:, c]  # (P, 3)
        rhs = -(np.einsum("pj,pj->p", row, o) + xy[:, c] * t[:, 2] - t[:, c])
        row, rhs = row[use], rhs[use]
        np.add.at(A, kp[use], row[:, :, None] * row[:, None, :])
        np.add.at(b, kp[use], row * rhs[:, None])
    out = np.full((count, 3), np.nan)
    ok = np.abs(np.linalg.det(A)) > 1e-18
    out[ok] = origin[ok] + np.linalg.solve(A[ok], b[ok][:, :, None])[:, :, 0]
    return out


def _best_hypotheses(obs: Observations, err_of: Any, max_error_px: float,
                     count: int) -> np.ndarray:  # fmt: skip
    """Per keypoint, the sparse point (among those it paired with) reprojecting within
    ``max_error_px`` into the most of its observations (ties: the smaller summed error);
    (count, 3), NaN for keypoints without observations."""
    hyp_kp, hyp_row = np.unique(np.stack([obs.keypoint, obs.sparse_row]), axis=1)
    # every (hypothesis, observation of its keypoint) pair
    order = np.argsort(obs.keypoint, kind="stable")
    starts = np.searchsorted(obs.keypoint[order], hyp_kp)
    lens = np.searchsorted(obs.keypoint[order], hyp_kp, "right") - starts
    h = np.repeat(np.arange(hyp_kp.size), lens)
    o = order[
        np.repeat(starts, lens) + np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens)
    ]
    e = err_of(obs.sparse_xyz[hyp_row[h]], o)
    inl = e < max_error_px
    votes = np.bincount(h, weights=inl, minlength=hyp_kp.size)
    cost = np.bincount(h, weights=np.where(inl, e, 0.0), minlength=hyp_kp.size)
    best_first = np.lexsort((cost, -votes, hyp_kp))  # by keypoint, most votes, least error
    first = best_first[np.r_[True, hyp_kp[best_first][1:] != hyp_kp[best_first][:-1]]]
    out = np.full((count, 3), np.nan)
    out[hyp_kp[first]] = obs.sparse_xyz[hyp_row[first]]
    return out


def triangulate_keypoints(
    rec: pycolmap.Reconstruction,
    obs: Observations,
    cloud_xyz: np.ndarray,
    options: TriangulationOptions,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The keypoints' positions (K, 3) float64: triangulated from their observations where
    well constrained (the mask, (K,)), else ``cloud_xyz``'s; and a report of how many and how
    far they moved. ``rec`` holds the train photos' poses and cameras."""
    cloud = np.asarray(cloud_xyz, dtype=np.float64)
    count = cloud.shape[0]
    xy, R, t, f = _views(rec, obs)
    kp = obs.keypoint.astype(np.int64)

    def err_of(X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return _errors_px(X, xy[rows], R[rows], t[rows], f[rows])

    X = _best_hypotheses(obs, err_of, options.max_error_px, count)
    every = np.arange(kp.size)
    for _ in range(2):  # re-collect the inliers of the solution, solve again
        inl = err_of(X[kp], every) < options.max_error_px
        solved = _solve(kp, np.where(np.isfinite(X), X, cloud), xy, R, t, inl, count)
        X = np.where(np.isfinite(solved), solved, X)
    inl = err_of(X[kp], every) < options.max_error_px
    photos = np.zeros(count, dtype=np.int64)
    pairs = np.unique(np.stack([kp[inl], obs.image[inl]]), axis=1)
    np.add.at(photos, pairs[0], 1)
    # the rays' spread: the largest angle between an inlier's ray and the keypoint's first one
    centres = -np.einsum("pji,pj->pi", R, t)
    ray = X[kp] - centres
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    first = np.full(count, -1)
    rows = np.flatnonzero(inl)
    have, at = np.unique(kp[rows], return_index=True)  # each keypoint's first inlier
    first[have] = rows[at]
    cos = np.einsum("pi,pi->p", ray, ray[np.maximum(first[kp], 0)])
    spread = np.zeros(count)
    np.maximum.at(spread, kp[inl], np.degrees(np.arccos(np.clip(cos[inl], -1.0, 1.0))))
    ok = (
        np.isfinite(X).all(axis=1)
        & (photos >= options.min_photos)
        & (spread >= options.min_angle_deg)
    )
    out = np.where(ok[:, None], X, cloud)
    paired = np.unique(kp)
    moved = np.linalg.norm(out[ok] - cloud[ok], axis=1)
    report = {
        "paired_keypoints": int(paired.size),
        "triangulated": int(ok.sum()),
        "too_few_photos": int(np.sum(photos[paired] < options.min_photos)),
        "too_small_angle": int(np.sum((photos[paired] >= options.min_photos)
                                      & (spread[paired] < options.min_angle_deg))),  # fmt: skip
        "moved_from_cloud": {f"p{q}": float(np.percentile(moved, q)) for q in (50, 90)}
        if moved.size
        else {},
        "options": {"max_error_px": options.max_error_px,
                    "min_angle_deg": options.min_angle_deg, "min_photos": options.min_photos},
    }  # fmt: skip
    return out, ok, report


__all__ = ["Observations", "TriangulationOptions", "triangulate_keypoints"]
