"""Refinement of a pose against the coloured dense map itself, by rendering and matching, and
its verification.

A Descriptor-Matcher pose is accurate to about the map's point spacing: a 3D keypoint and the
SIFT keypoint it matched lie only within α of each other. Starting from that pose, each round
renders the map as the query camera would see it (:func:`descloc.pointcloud.splat.
render_splats`), extracts SIFT on the render with the query's own extractor, matches the
query's SIFT to the render's (guided: within ``search_radius`` of the same pixel, since the
render is taken from the current pose; nearest descriptor with Lowe's ratio test; mutual),
lifts each matched render keypoint to 3D through the render's depth (bilinear, and only where
the four depths around it agree, so nothing is lifted across a depth edge), and estimates the
pose again with the robust estimator (:func:`descloc.localization.robust.estimate_pose`).
Rounds go on while the inlier count grows and the camera still moves; the pose of the round
with the most inliers is the result.

Verification: a wrong pose renders a view the photo does not match, so its first round finds
few consistent matches. A pose whose first round has fewer than ``min_inliers`` inliers is
reported unregistered, with the reason. Only the map is used: no database image.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pycolmap
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from descloc.localization.localizers import pinhole_view
from descloc.localization.robust import PoseOptions, estimate_pose
from descloc.pointcloud.splat import render_splats
from descloc.sfm.sift import Features2D, SiftExtractor
from descloc.utils.geometry import Pose


@dataclass(kw_only=True)
class RenderMatchOptions:
    """Options of :func:`refine_by_rendering`."""

    max_rounds: int = 4  # render-match-estimate rounds at most
    splat_scale: float = 3.0  # splat diameter / the median spacing's footprint in pixels
    fill_px: float = 3.0  # holes between splats filled up to this many pixels from a splat
    max_splat_radius: float = 8.0  # pixels
    ratio: float = 0.8  # Lowe's ratio between the best and second-best render keypoint
    search_radius_rel: float = 0.02  # guided matching radius, a share of the larger side
    depth_tolerance: float = 0.01  # the four depths around a keypoint agree within this share
    inlier_threshold_rel: float = 0.004  # inlier reprojection error, share of the larger side
    inlier_threshold_min_px: float = 2.0  # ... but at least this many pixels
    min_inliers: int = 50  # verification: a first round with fewer inliers rejects the pose
    min_inlier_ratio: float = 0.3  # ... or with a smaller share of its render matches
    converged_spacing: float = 0.05  # stop when the camera moves less than this many spacings
    pose: PoseOptions = field(default_factory=lambda: PoseOptions(min_inliers=12))

    def __post_init__(self) -> None:
        if self.max_rounds < 1:
            raise ValueError(f"max_rounds must be >= 1, got {self.max_rounds}")
        if not 0 < self.ratio <= 1:
            raise ValueError(f"ratio must lie in (0, 1], got {self.ratio}")
        if not (self.splat_scale > 0 and self.max_splat_radius >= 0.5):
            raise ValueError("splat_scale must be > 0 and max_splat_radius >= 0.5")
        if not (self.search_radius_rel > 0 and self.depth_tolerance > 0):
            raise ValueError("search_radius_rel and depth_tolerance must be > 0")


@dataclass
class Refinement:
    """The outcome of :func:`refine_by_rendering`."""

    registered: bool
    cam_from_world: Pose | None  # the refined pose (None when rejected)
    inliers: int  # of the kept round
    matches: int  # render matches of the kept round
    rounds: int  # rounds run
    first_inliers: int  # inliers of the first round (the verification's count)
    reason: str = ""  # why it was rejected
    seconds: dict[str, float] = field(default_factory=dict)  # render, sift, match, pose


def guided_matches(
    query: Features2D,
    render: Features2D,
    *,
    radius: float,
    ratio: float,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Mutual nearest-descriptor matches between keypoints at most ``radius`` pixels apart that
    pass Lowe's ``ratio`` test: (query indices, render indices, scores 1 - d1/d2). A query
    keypoint with a single candidate passes the ratio test."""
    empty = np.zeros(0, np.int64)
    if len(query) == 0 or len(render) == 0:
        return empty, empty, np.zeros(0)
    pairs = cKDTree(query.points2D).sparse_distance_matrix(
        cKDTree(render.points2D), radius, output_type="ndarray"
    )
    if len(pairs) == 0:
        return empty, empty, np.zeros(0)
    qi, ri = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    dq = query.descriptors[qi].astype(np.float32)
    dr = render.descriptors[ri].astype(np.float32)
    dist = np.sqrt(((dq - dr) ** 2).sum(axis=1))
    # per query keypoint: its nearest and second-nearest candidate
    order = np.lexsort((dist, qi))
    qi, ri, dist = qi[order], ri[order], dist[order]
    first = np.r_[True, qi[1:] != qi[:-1]]
    start = np.flatnonzero(first)
    second = start + 1
    has_second = np.zeros(len(start), bool)
    ok = second < len(qi)
    has_second[ok] = qi[second[ok]] == qi[start[ok]]
    d1 = dist[start]
    d2 = np.where(has_second, dist[np.minimum(second, len(qi) - 1)], np.inf)
    keep = d1 < ratio * d2
    bq, br, bd = qi[start][keep], ri[start][keep], d1[keep]
    score = 1.0 - np.divide(bd, d2[keep], out=np.zeros_like(bd), where=np.isfinite(d2[keep]))
    # mutual: each render keypoint keeps only its nearest query keypoint among those left
    order = np.lexsort((bd, br))
    bq, br, bd, score = bq[order], br[order], bd[order], score[order]
    first = np.r_[True, br[1:] != br[:-1]]
    return bq[first], br[first], score[first]


def depth_at(
    depth: NDArray[np.float64], points2D: NDArray[np.floating], tolerance: float
) -> NDArray[np.float64]:
    """Bilinear depth at COLMAP pixel positions (N, 2), NaN where one of the four pixels around
    is empty or their depths differ by more than ``tolerance`` of the nearest (a depth edge)."""
    h, w = depth.shape
    p = np.asarray(points2D, dtype=np.float64) - 0.5  # pixel centres at integers
    x0, y0 = np.floor(p[:, 0]).astype(np.int64), np.floor(p[:, 1]).astype(np.int64)
    out = np.full(len(p), np.nan)
    inside = (x0 >= 0) & (y0 >= 0) & (x0 + 1 < w) & (y0 + 1 < h)
    x0, y0, fx, fy = x0[inside], y0[inside], p[inside, 0] - x0[inside], p[inside, 1] - y0[inside]
    z = np.stack([depth[y0, x0], depth[y0, x0 + 1], depth[y0 + 1, x0], depth[y0 + 1, x0 + 1]])
    finite = np.isfinite(z).all(axis=0)
    zmin = np.where(finite, z.min(axis=0), 1.0)
    flat = finite & (z.max(axis=0) - zmin <= tolerance * zmin)
    weights = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
    value = (np.where(np.isfinite(z), z, 0.0) * weights).sum(axis=0)
    out[np.flatnonzero(inside)[flat]] = value[flat]
    return out


def _lift(
    camera: pycolmap.Camera, pose: Pose, points2D: NDArray[np.floating], z: NDArray[np.float64]
) -> NDArray[np.float64]:
    """World points seen at ``points2D`` at depth ``z`` (along the optical axis)."""
    rays = np.asarray(camera.cam_from_img(np.asarray(points2D, dtype=np.float64)))
    rays = np.c_[rays, np.ones(len(rays))] if rays.shape[1] == 2 else rays / rays[:, 2:3]
    cam = rays * z[:, None]
    return (cam - pose.t) @ pose.R  # R^T (x_cam - t), row-wise


def _sift_sized(camera: pycolmap.Camera, max_size: int) -> pycolmap.Camera:
    """The camera at the size COLMAP's SIFT reads the image (``Bitmap.thumbnail``)."""
    side = max(camera.width, camera.height)
    if side <= max_size:
        return camera
    small = copy.copy(camera)
    bitmap = pycolmap.Bitmap.from_array(np.zeros((camera.height, camera.width), np.uint8))
    bitmap.thumbnail(max_size)  # its rounding of the size, not ours
    small.rescale(bitmap.width, bitmap.height)
    return small


def refine_by_rendering(
    query: Features2D,
    camera: pycolmap.Camera,
    cam_from_world: Pose,
    *,
    points3D: NDArray[np.floating],
    colors: NDArray[np.uint8],
    spacing: float,
    sift: SiftExtractor,
    options: RenderMatchOptions,
) -> Refinement:
    """Refine ``cam_from_world`` (world-to-camera) of the query whose SIFT is ``query`` against
    the coloured map (``points3D`` (N, 3), ``colors`` (N, 3), median point ``spacing``)."""
    seconds = {"render": 0.0, "sift": 0.0, "match": 0.0, "pose": 0.0}
    # render at the size SIFT sees the query (its extractor downscales to max_image_size):
    # the same scale space for both images, and a fraction of the pixels of a large photo
    view = _sift_sized(camera, sift.options.max_image_size)
    to_full = np.array([camera.width / view.width, camera.height / view.height], np.float32)
    radius = options.search_radius_rel * max(camera.width, camera.height)
    side = max(camera.width, camera.height)
    threshold = max(options.inlier_threshold_min_px, options.inlier_threshold_rel * side)
    pose_options = replace(options.pose, inlier_threshold_px=threshold)
    current = cam_from_world
    best: tuple[int, int, Pose] | None = None  # (inliers, matches, pose)
    first_inliers = -1
    reason = ""
    rounds = 0
    for rounds in range(1, options.max_rounds + 1):
        t0 = time.perf_counter()
        image, depth = render_splats(
            points3D, colors, view, current, spacing=spacing,
            scale=options.splat_scale, max_radius=options.max_splat_radius, fill=options.fill_px,
        )  # fmt: skip
        t1 = time.perf_counter()
        grey = pycolmap.Bitmap.from_array(image).clone_as_grey()
        rendered = sift.extract(grey)  # keypoints in the render's pixels
        full = Features2D(rendered.points2D * to_full, rendered.scales, rendered.descriptors)
        t2 = time.perf_counter()
        qi, ri, score = guided_matches(query, full, radius=radius, ratio=options.ratio)
        z = depth_at(depth, rendered.points2D[ri], options.depth_tolerance)
        ok = np.isfinite(z)
        qi, ri, score, z = qi[ok], ri[ok], score[ok], z[ok]
        X = _lift(view, current, rendered.points2D[ri], z)
        t3 = time.perf_counter()
        uv, K = pinhole_view(camera, query.points2D[qi])
        result = estimate_pose(
            uv, X, K, (camera.width, camera.height), scores=score, options=pose_options
        )
        t4 = time.perf_counter()
        for key, dt in zip(seconds, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            seconds[key] += dt
        inliers = result.num_inliers if result.registered else 0
        if rounds == 1:
            first_inliers = inliers
            if inliers < max(options.min_inliers, options.min_inlier_ratio * len(qi)):
                reason = (
                    f"render check: {inliers} inliers of {len(qi)} render matches (at least "
                    f"{options.min_inliers} and {options.min_inlier_ratio:.0%} needed)"
                )
                break
        if not result.registered:
            break  # keep the round before
        pose = Pose(result.cam_from_world_R, result.cam_from_world_t)
        moved = float(np.linalg.norm(pose.center - current.center))
        best = (inliers, len(qi), pose)
        current = pose
        if moved < options.converged_spacing * spacing:
            break
    if best is None:
        return Refinement(
            registered=False, cam_from_world=None, inliers=0, matches=0, rounds=rounds,
            first_inliers=max(first_inliers, 0), reason=reason or "no pose", seconds=seconds,
        )  # fmt: skip
    return Refinement(
        registered=True, cam_from_world=best[2], inliers=best[0], matches=best[1], rounds=rounds,
        first_inliers=first_inliers, seconds=seconds,
    )  # fmt: skip
