"""Refinement of a pose against the coloured dense map itself, by rendering and matching, and
its verification (the method ``descriptor_matcher_refined``, docs/method.md section 3b).

A Descriptor-Matcher pose is accurate to about the map's point spacing: a 3D keypoint and the
SIFT keypoint it matched lie only within α of each other. Starting from that pose, at a working
size (``max_image_size``) each round renders the map as the query camera would see it
(:func:`descloc.pointcloud.splat.render_splats`), extracts SIFT on the query and on the render
with one extractor (OpenCV's by default, or COLMAP's), matches the two (guided: near the same
pixel, since the render is taken from the current pose; nearest descriptor with Lowe's ratio
test; mutual), lifts each matched render keypoint to 3D through the render's depth (bilinear,
and only where the depths around it agree, so nothing is lifted across a depth edge), and
estimates the pose again with the robust estimator
(:func:`descloc.localization.robust.estimate_pose`). Rounds go on until ``max_rounds`` or until
the camera stops moving; the final pose is fitted to the inliers of every round together.

Verification: a wrong pose renders a view the photo does not match, so its first round finds
few consistent matches. A pose whose first round has fewer than ``min_inliers`` inliers (or
fewer than ``min_inlier_ratio`` of its render matches) is reported unregistered, with the
reason.

The final fit (``points``): a render's depth is only as accurate as the dense map, so by
default (``sfm``) the pose the render supports is fitted once more to the SfM model's points,
matched to the photo's COLMAP SIFT by guided matching from that pose against the train
observations' descriptors (:mod:`descloc.localization.guided`, the SfM baseline's index);
``render`` keeps the render's points (the map alone, no train descriptor).
"""

from __future__ import annotations

import copy
import functools
import json
import logging
import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal, get_args

import cv2
import numpy as np
import pycolmap
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from descloc.errors import InputError
from descloc.localization.guided import IndexedPoints, guided_point_matches
from descloc.localization.localizers import pinhole_view
from descloc.localization.results import QueryResult, is_registered
from descloc.localization.robust import PoseOptions, estimate_pose
from descloc.pointcloud.splat import render_splats
from descloc.sfm.sift import Features2D, SiftExtractor, SiftOptions
from descloc.utils.geometry import Pose

Extractor = Literal["opencv", "colmap"]
Points = Literal["render", "sfm"]
logger = logging.getLogger(__name__)


@dataclass(kw_only=True)
class RenderMatchOptions:
    """Options of :class:`RenderMatcher`."""

    max_rounds: int = 1  # render-match-estimate rounds at most
    max_image_size: int = 1200  # query and render are matched at most this size (pixels)
    extractor: Extractor = "opencv"  # SIFT of both images: OpenCV's, or COLMAP's (slower)
    max_features: int = 8192  # SIFT keypoints per image at most
    contrast_threshold: float = 0.01  # OpenCV SIFT's contrastThreshold (its default: 0.04)
    splat_scale: float = 3.0  # splat diameter / the median spacing's footprint in pixels
    fill_px: float = 3.0  # holes between splats filled up to this many pixels from a splat
    max_splat_radius: float = 8.0  # pixels
    ratio: float = 0.8  # Lowe's ratio between the best and second-best render keypoint
    search_radius_rel: float = 0.02  # guided matching radius, a share of the larger side
    later_radius_thresholds: float = 3.0  # ... after the first round: this many inlier thresholds
    depth_tolerance: float = 0.01  # the depths around a keypoint agree within this share
    edge_margin_px: int = 0  # ... over its 2x2 pixels and this many more on every side
    inlier_threshold_rel: float = 0.004  # inlier reprojection error, share of the larger side
    inlier_threshold_min_px: float = 2.0  # ... but at least this many pixels
    min_inliers: int = 50  # verification: a first round with fewer inliers rejects the pose
    min_inlier_ratio: float = 0.3  # ... or with a smaller share of its render matches
    converged_spacing: float = 0.05  # stop when the camera moves less than this many spacings
    pool_rounds: bool = True  # the final pose is fitted to every round's inliers together
    # the final fit's 3D points: the render's depth, or the SfM model's points by guided
    # matching of the photo's COLMAP SIFT from the render's pose (the render then verifies)
    points: Points = "sfm"
    sfm_radius_thresholds: float = 1.0  # ... first guided radius, in the full photo's thresholds
    sfm_rounds: int = 2  # ... guided rounds (the later ones within one threshold)
    final_loss_scale_px: float | None = 0.5  # ... its final Cauchy refinement (None: none)
    pose: PoseOptions = field(default_factory=lambda: PoseOptions(min_inliers=12))

    def __post_init__(self) -> None:
        if self.max_rounds < 1:
            raise ValueError(f"max_rounds must be >= 1, got {self.max_rounds}")
        if self.max_image_size < 64 or self.max_features < 1:
            raise ValueError("max_image_size must be >= 64 and max_features >= 1")
        if self.extractor not in get_args(Extractor):
            raise ValueError(f"extractor must be one of {get_args(Extractor)}")
        if self.points not in get_args(Points):
            raise ValueError(f"points must be one of {get_args(Points)}")
        if self.sfm_rounds < 1 or not self.sfm_radius_thresholds >= 1:
            raise ValueError("sfm_rounds must be >= 1 and sfm_radius_thresholds >= 1")
        if not 0 < self.ratio <= 1:
            raise ValueError(f"ratio must lie in (0, 1], got {self.ratio}")
        if not (self.splat_scale > 0 and self.max_splat_radius >= 0.5):
            raise ValueError("splat_scale must be > 0 and max_splat_radius >= 0.5")
        if not (self.search_radius_rel > 0 and self.depth_tolerance > 0):
            raise ValueError("search_radius_rel and depth_tolerance must be > 0")


def refine_options(params: Mapping[str, Any], *, seed: int) -> RenderMatchOptions:
    """RenderMatchOptions from a dataset's validated ``params`` (section refine; its
    ``enabled`` switch is the workflow's, not the refinement's)."""
    known = {f.name for f in fields(RenderMatchOptions)} - {"pose"}
    values = {k: v for k, v in params["refine"].items() if k in known}
    return RenderMatchOptions(**values, pose=PoseOptions(min_inliers=12, seed=seed))


@dataclass
class Refinement:
    """The outcome of :meth:`RenderMatcher.refine`."""

    registered: bool
    cam_from_world: Pose | None  # the refined pose (None when rejected)
    inliers: int  # of the final fit
    matches: int  # matches of the final fit: the rounds' render matches, or the guided ones
    rounds: int  # rounds run
    first_inliers: int  # inliers of the first round (the verification's count)
    reason: str = ""  # why it was rejected
    seconds: dict[str, float] = field(default_factory=dict)  # render, sift, match, pose
    moves: list[float] = field(default_factory=list)  # camera motion per round, in spacings
    inlier_points2D: NDArray[np.float64] | None = None  # (I, 2) query keypoints (its pixels)
    inlier_points3D: NDArray[np.float64] | None = None  # (I, 3) the map points they matched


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
    # |a - b|^2 = |a|^2 + |b|^2 - 2 a.b, the dot products in float32 (exact for uint8 SIFT)
    fq = query.descriptors.astype(np.float32)
    fr = render.descriptors.astype(np.float32)
    nq, nr = (fq * fq).sum(axis=1), (fr * fr).sum(axis=1)
    dot = np.einsum("ij,ij->i", fq[qi], fr[ri])
    dist = np.sqrt(np.maximum(nq[qi] + nr[ri] - 2.0 * dot, 0.0))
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
    depth: NDArray[np.float64],
    points2D: NDArray[np.floating],
    tolerance: float,
    *,
    margin: int = 0,
) -> NDArray[np.float64]:
    """Bilinear depth at COLMAP pixel positions (N, 2), NaN where a pixel of the 2x2 block
    around a position, grown by ``margin`` pixels on every side, is empty or where their
    depths differ by more than ``tolerance`` of the nearest (a depth edge, or the map's
    silhouette: a keypoint there describes the splats' outline, not the surface)."""
    h, w = depth.shape
    p = np.asarray(points2D, dtype=np.float64) - 0.5  # pixel centres at integers
    x0, y0 = np.floor(p[:, 0]).astype(np.int64), np.floor(p[:, 1]).astype(np.int64)
    out = np.full(len(p), np.nan)
    inside = (x0 >= margin) & (y0 >= margin) & (x0 + 1 + margin < w) & (y0 + 1 + margin < h)
    x0, y0, fx, fy = x0[inside], y0[inside], p[inside, 0] - x0[inside], p[inside, 1] - y0[inside]
    z = np.stack([depth[y0, x0], depth[y0, x0 + 1], depth[y0 + 1, x0], depth[y0 + 1, x0 + 1]])
    filled = np.where(np.isfinite(z), z, np.inf)
    zlo, zhi = filled.min(axis=0), filled.max(axis=0)
    if margin > 0:
        filled = np.where(np.isfinite(depth), depth, np.inf)
        size = 2 + 2 * margin  # the 2x2 block and its margin; the block's top-left at x0, y0
        lo = ndimage.minimum_filter(filled, size=size, origin=-1)  # rows y0 - margin .. y0 + 1
        hi = ndimage.maximum_filter(filled, size=size, origin=-1)  # + margin, columns alike
        zlo, zhi = lo[y0, x0], hi[y0, x0]
    flat = np.isfinite(zhi)
    flat[flat] = zhi[flat] - zlo[flat] <= tolerance * zlo[flat]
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


def working_camera(camera: pycolmap.Camera, max_size: int) -> pycolmap.Camera:
    """The camera of the image downscaled to at most ``max_size`` pixels, with COLMAP's
    rounding of the size (``Bitmap.thumbnail``); the camera itself when it is smaller."""
    if max(camera.width, camera.height) <= max_size:
        return camera
    small = copy.copy(camera)
    small.rescale(*_thumbnail_size(camera.width, camera.height, max_size))
    return small


@functools.lru_cache(maxsize=64)
def _thumbnail_size(width: int, height: int, max_size: int) -> tuple[int, int]:
    bitmap = pycolmap.Bitmap.from_array(np.zeros((height, width), np.uint8))
    bitmap.thumbnail(max_size)
    return bitmap.width, bitmap.height


class _OpenCvSift:
    """OpenCV's SIFT, keypoints moved to COLMAP pixels (top-left pixel centre at 0.5, 0.5)."""

    def __init__(self, max_features: int, contrast_threshold: float) -> None:
        self._sift = cv2.SIFT_create(nfeatures=max_features, contrastThreshold=contrast_threshold)

    def __call__(self, grey: NDArray[np.uint8]) -> Features2D:
        keypoints, descriptors = self._sift.detectAndCompute(grey, None)
        if not keypoints:
            return Features2D(
                np.zeros((0, 2), np.float32), np.zeros(0, np.float32), np.zeros((0, 128), np.uint8)
            )
        xy = np.array([k.pt for k in keypoints], np.float32) + 0.5
        scales = np.array([k.size for k in keypoints], np.float32) / 2
        return Features2D(xy, scales, np.clip(descriptors, 0, 255).astype(np.uint8))


class _ColmapSift:
    """COLMAP's CPU SIFT (the extractor of the sparse stage and the Descriptor-Matcher)."""

    def __init__(self, max_features: int, max_size: int) -> None:
        self._sift = SiftExtractor(
            SiftOptions(max_image_size=max_size, max_num_features=max_features)
        )

    def __call__(self, grey: NDArray[np.uint8]) -> Features2D:
        return self._sift.extract(pycolmap.Bitmap.from_array(np.ascontiguousarray(grey)))


class RenderMatcher:
    """Refines and verifies poses against one coloured map (``points3D`` (N, 3), ``colors``
    (N, 3) uint8, median point ``spacing``), reusing one SIFT extractor; with ``points: sfm``
    the final fit is to the SfM model's points (``indexed``), matched by the photo's COLMAP
    SIFT that :meth:`refine` is given (the localizer's)."""

    def __init__(
        self,
        points3D: NDArray[np.floating],
        colors: NDArray[np.uint8],
        spacing: float,
        options: RenderMatchOptions,
        *,
        indexed: IndexedPoints | None = None,
    ) -> None:
        if not (np.isfinite(spacing) and spacing > 0):
            raise ValueError(f"the map's spacing must be a positive number, got {spacing}")
        if options.points == "sfm" and indexed is None:
            raise ValueError("points: sfm needs the SfM points (indexed)")
        self.points3D, self.colors, self.spacing = points3D, colors, float(spacing)
        self.options = options
        self.indexed = indexed
        self._sift: Callable[[NDArray[np.uint8]], Features2D] = (
            _OpenCvSift(options.max_features, options.contrast_threshold)
            if options.extractor == "opencv"
            else _ColmapSift(options.max_features, options.max_image_size)
        )

    def _render_matches(
        self,
        query: Features2D,
        view: pycolmap.Camera,
        current: Pose,
        radius: float,
        seconds: dict[str, float],
    ) -> tuple[NDArray, NDArray, NDArray]:
        """One round's correspondences: the map rendered from ``current``, its SIFT matched to
        the ``query``'s within ``radius`` pixels, each match lifted to 3D by the render's
        depth; the query keypoints matched, their scores and the 3D points. Adds the round's
        render, SIFT and matching times to ``seconds``."""
        o = self.options
        t0 = time.perf_counter()
        rgb, depth = render_splats(
            self.points3D, self.colors, view, current, spacing=self.spacing,
            scale=o.splat_scale, max_radius=o.max_splat_radius, fill=o.fill_px,
        )  # fmt: skip
        t1 = time.perf_counter()
        rendered = self._sift(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        t2 = time.perf_counter()
        qi, ri, score = guided_matches(query, rendered, radius=radius, ratio=o.ratio)
        z = depth_at(depth, rendered.points2D[ri], o.depth_tolerance, margin=o.edge_margin_px)
        ok = np.isfinite(z)
        qi, ri, score, z = qi[ok], ri[ok], score[ok], z[ok]
        X = _lift(view, current, rendered.points2D[ri], z)
        seconds["render"] += t1 - t0
        seconds["sift"] += t2 - t1
        seconds["match"] += time.perf_counter() - t2
        return qi, score, X

    def refine(
        self,
        image: NDArray[np.uint8],
        camera: pycolmap.Camera,
        cam_from_world: Pose,
        features: Features2D | None = None,
    ) -> Refinement:
        """Refine ``cam_from_world`` (world-to-camera) of the query photo ``image`` (grey,
        (H, W) uint8 at ``camera``'s size) taken by ``camera``; with ``points: sfm``,
        ``features`` is the photo's COLMAP SIFT (the localizer's, in its pixels).

        Long: the render-match-estimate rounds share the current pose, the pooled
        inliers, the timings and the stopping state; one round's correspondences
        (:meth:`_render_matches`) and the pooled fit (:func:`_pooled_pose`) are their
        own functions.
        """
        o = self.options
        seconds = {"render": 0.0, "sift": 0.0, "match": 0.0, "pose": 0.0}
        if o.points == "sfm" and features is None:
            raise ValueError("points: sfm needs the photo's SIFT (features)")
        if image.shape != (camera.height, camera.width):
            raise ValueError(
                f"the query image is {image.shape[1]}x{image.shape[0]}, its camera "
                f"{camera.width}x{camera.height}"
            )
        t0 = time.perf_counter()
        view = working_camera(camera, o.max_image_size)
        small = (
            image
            if view is camera
            else cv2.resize(image, (view.width, view.height), interpolation=cv2.INTER_AREA)
        )
        query = self._sift(small)
        seconds["sift"] += time.perf_counter() - t0
        side = max(view.width, view.height)
        radius = o.search_radius_rel * side
        threshold = max(o.inlier_threshold_min_px, o.inlier_threshold_rel * side)
        later = min(radius, o.later_radius_thresholds * threshold)  # the pose is near by then
        pose_options = replace(o.pose, inlier_threshold_px=threshold)
        current = cam_from_world
        best: Pose | None = None
        pooled: list[tuple[NDArray, NDArray, NDArray, NDArray]] = []  # per round's inliers:
        # undistorted pixels, scores, map points, query keypoints (the query's own pixels)
        to_full = np.array([camera.width / view.width, camera.height / view.height])
        first_inliers = -1
        reason = ""
        rounds = 0
        moves: list[float] = []
        round_matches: list[int] = []
        K = np.eye(3)
        for rounds in range(1, o.max_rounds + 1):
            qi, score, X = self._render_matches(
                query, view, current, radius if rounds == 1 else later, seconds
            )
            t0 = time.perf_counter()
            uv, K = pinhole_view(view, query.points2D[qi])
            result = estimate_pose(
                uv, X, K, (view.width, view.height), scores=score, options=pose_options
            )
            seconds["pose"] += time.perf_counter() - t0
            inliers = result.num_inliers if result.registered else 0
            if rounds == 1:
                first_inliers = inliers
                if inliers < max(o.min_inliers, o.min_inlier_ratio * len(qi)):
                    reason = (
                        f"render check: {inliers} inliers of {len(qi)} render matches (at "
                        f"least {o.min_inliers} and {o.min_inlier_ratio:.0%} needed)"
                    )
                    break
            if not result.registered:
                break  # keep the round before
            pose = Pose(result.cam_from_world_R, result.cam_from_world_t)
            moved = float(np.linalg.norm(pose.center - current.center))
            moves.append(moved / self.spacing)
            keep = result.inliers
            pooled.append((uv[keep], score[keep], X[keep], query.points2D[qi][keep] * to_full))
            round_matches.append(len(qi))
            best = current = pose
            if moved < o.converged_spacing * self.spacing:
                break
        matches = round_matches[-1] if round_matches else 0
        if best is not None and o.pool_rounds and len(pooled) > 1:
            t0 = time.perf_counter()
            together = _pooled_pose(pooled, K, (view.width, view.height), pose_options)
            seconds["pose"] += time.perf_counter() - t0
            if together is not None:
                best, pooled = together
                matches = sum(round_matches)
        if best is None:
            return Refinement(
                registered=False, cam_from_world=None, inliers=0, matches=0, rounds=rounds,
                first_inliers=max(first_inliers, 0), reason=reason or "no pose",
                seconds=seconds, moves=moves,
            )  # fmt: skip
        _, _, X, q = pooled[-1]
        if o.points == "sfm":
            assert features is not None
            fitted = self._sfm_fit(features, camera, best, seconds)
            if fitted is None:
                logger.warning(
                    "the SfM points' guided fit failed; the pose stays the render's (%d "
                    "inliers)", len(X),
                )  # fmt: skip
            else:
                best, matches, q, X = fitted
        return Refinement(
            registered=True, cam_from_world=best, inliers=len(X), matches=matches,
            rounds=rounds, first_inliers=first_inliers, seconds=seconds, moves=moves,
            inlier_points2D=q, inlier_points3D=X,
        )  # fmt: skip

    def _sfm_fit(
        self,
        feats: Features2D,
        camera: pycolmap.Camera,
        start: Pose,
        seconds: dict[str, float],
    ) -> tuple[Pose, int, NDArray, NDArray] | None:
        """The pose fitted to the SfM model's points (:attr:`indexed`), matched to the photo's
        COLMAP SIFT ``feats`` by :func:`~descloc.localization.guided.guided_point_matches` from
        ``start``: ``sfm_rounds`` rounds, the first within ``sfm_radius_thresholds``
        thresholds of the full photo (the rule of ``inlier_threshold_*`` at its size), the
        later within one; the pose, the last round's matches, its inliers' query pixels and
        points (None where a round finds no pose)."""
        o = self.options
        assert self.indexed is not None
        size = (int(camera.width), int(camera.height))
        threshold = max(o.inlier_threshold_min_px, o.inlier_threshold_rel * max(size))
        options = replace(
            o.pose, inlier_threshold_px=threshold, final_loss_scale_px=o.final_loss_scale_px
        )
        uv, K = pinhole_view(camera, feats.points2D)
        pose = start
        for k in range(o.sfm_rounds):
            t0 = time.perf_counter()
            qi, pi, score = guided_point_matches(
                uv, feats.descriptors, K, size, pose, self.indexed, ratio=o.ratio,
                radius=threshold * (o.sfm_radius_thresholds if k == 0 else 1.0),
            )  # fmt: skip
            t1 = time.perf_counter()
            X = self.indexed.points3D[pi]
            result = estimate_pose(uv[qi], X, K, size, scores=score, options=options)
            seconds["match"] += t1 - t0
            seconds["pose"] += time.perf_counter() - t1
            if not result.registered:
                return None
            pose = Pose(result.cam_from_world_R, result.cam_from_world_t)
        keep = result.inliers
        return pose, len(qi), feats.points2D[qi][keep].astype(np.float64), X[keep]


def _pooled_pose(
    pooled: list[tuple[NDArray, NDArray, NDArray, NDArray]],
    K: NDArray,
    size: tuple[int, int],
    options: PoseOptions,
) -> tuple[Pose, list[tuple[NDArray, NDArray, NDArray, NDArray]]] | None:
    """The pose from every round's inliers fitted together, and its inliers (None where it
    fails): each round's render gives its own, independent correspondences (its keypoints,
    its depth), so the pose no longer follows one render's noise."""
    uv, score, X, q = (np.concatenate(a) for a in zip(*pooled, strict=True))
    result = estimate_pose(uv, X, K, size, scores=score, options=options)
    if not result.registered:
        return None
    keep = result.inliers
    return Pose(result.cam_from_world_R, result.cam_from_world_t), [
        (uv[keep], score[keep], X[keep], q[keep])
    ]


def read_grey(path: Path) -> NDArray[np.uint8]:
    """A query photo as COLMAP reads it for SIFT (grey, no EXIF rotation), (H, W) uint8."""
    return np.asarray(SiftExtractor.read(path).to_array(), dtype=np.uint8)


def map_spacing(report: str | os.PathLike[str]) -> float:
    """The map's median point spacing from its ``map.json`` report."""
    with open(report) as fh:
        value = json.load(fh).get("median_spacing")
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InputError(f"{report}: median_spacing must be a positive number, got {value!r}")
    return float(value)


def load_render_matcher(
    map_path: str | os.PathLike[str],
    map_report: str | os.PathLike[str],
    options: RenderMatchOptions,
    *,
    index: str | os.PathLike[str] | None = None,
) -> RenderMatcher:
    """The :class:`RenderMatcher` of the dense map ``map_path`` (its spacing from
    ``map_report``), with ``points: sfm`` the SfM points and descriptors of the SfM
    baseline's ``index``; a map without colours is an InputError naming the file and the
    switch that leaves the refinement out."""
    from descloc.localization.sfm_baseline import BaselineIndex
    from descloc.pointcloud.formats import read_point_cloud

    cloud = read_point_cloud(Path(map_path))
    if cloud.colors is None:
        raise InputError(
            f"{map_path}: the map has no colours, which the refinement renders; set "
            f"refine: {{enabled: false}} in the dataset's overrides to leave it out"
        )
    indexed = None
    if options.points == "sfm":
        if index is None:
            raise ValueError("points: sfm needs the SfM baseline's index")
        b = BaselineIndex.load(Path(index))
        indexed = IndexedPoints(b.points3D, b.obs_point, b.descriptors())
    return RenderMatcher(
        cloud.points, cloud.colors, map_spacing(map_report), options, indexed=indexed
    )


def refine_located(
    matcher: RenderMatcher,
    rows: Any,
    *,
    image_of: Callable[[str], Path],
    camera_of: Callable[[str], pycolmap.Camera],
    features_of: Callable[[str], Features2D] | None = None,
) -> list[QueryResult]:
    """Refine every registered pose of ``rows`` (a Descriptor-Matcher poses table as
    :func:`~descloc.localization.results.read_poses` reads it, with ``seconds`` and, where
    present, ``reason``) against the map of ``matcher``; the photo of query ``name`` is
    ``image_of(name)``, its intrinsics ``camera_of(name)`` and, for ``points: sfm``, its SIFT
    as the Descriptor-Matcher extracted it ``features_of(name)``. A query the Descriptor-Matcher
    did not register stays unregistered with its reason; a query's ``seconds`` is the
    Descriptor-Matcher's plus the refinement's."""
    results = []
    for row in rows.itertuples(index=False):
        name = str(row.image)
        before = float(row.seconds)
        if not is_registered(row.registered):
            reason = row.reason if isinstance(getattr(row, "reason", ""), str) else ""
            results.append(
                QueryResult(name, False, seconds=before, reason=f"descriptor_matcher: {reason}")
            )
            continue
        pose = Pose.from_quat_t([row.qw, row.qx, row.qy, row.qz], [row.tx, row.ty, row.tz])
        t0 = time.perf_counter()
        image = read_grey(image_of(name))
        read_s = time.perf_counter() - t0
        feats = None if features_of is None else features_of(name)
        ref = matcher.refine(image, camera_of(name), pose, feats)
        timing = {"read": read_s, **ref.seconds}
        total = before + sum(timing.values())
        if ref.registered:
            assert ref.cam_from_world is not None
            r = QueryResult(
                name, True, ref.cam_from_world.R, ref.cam_from_world.t,
                inliers=ref.inliers, matches=ref.matches, seconds=total, timing=timing,
                inlier_points2D=ref.inlier_points2D, inlier_points3D=ref.inlier_points3D,
            )  # fmt: skip
        else:
            logger.warning("%s: rejected by the render check (%s)", name, ref.reason)
            r = QueryResult(name, False, seconds=total, timing=timing, reason=ref.reason)
        logger.info(
            "%s: %s, %d inliers (first round %d), %d rounds, %.2f s", name,
            "refined" if ref.registered else "rejected", ref.inliers, ref.first_inliers,
            ref.rounds, sum(timing.values()),
        )  # fmt: skip
        results.append(r)
    return results
