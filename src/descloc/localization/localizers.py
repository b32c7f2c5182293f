"""Query localization: COLMAP SIFT of the query, then one of two :class:`Localizer`s, the
Descriptor-Matcher (shortlist, forest scores, one-to-one selection, P3P + MLESAC) or the SfM
baseline. Each query gives a :class:`~descloc.localization.results.QueryResult` (world-to-camera,
in the ground-truth frame); a failure is recorded in it, never dropped."""

from __future__ import annotations

import logging
import math
import os
import time
import traceback
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np
import pycolmap

from descloc.data import Camera, has_file, read_cameras, read_meta
from descloc.errors import InputError
from descloc.localization.results import QueryResult
from descloc.localization.robust import PoseOptions, estimate_pose
from descloc.sfm.sift import Features2D, SiftExtractor, SiftOptions

if TYPE_CHECKING:
    from scipy import sparse

    from descloc.localization.intrinsics import FovBounds
    from descloc.localization.sfm_baseline import BaselineIndex, BaselineOptions
    from descloc.matching.matcher import Matcher

logger = logging.getLogger(__name__)


KEYPOINT_POSITIONS = ("observations", "triangulated", "cloud")


@dataclass(kw_only=True)
class LocalizeOptions:
    """Options of the query step (both methods)."""

    sift: SiftOptions = field(default_factory=SiftOptions)  # the sparse stage's SIFT
    max_query_features: int | None = 3000  # DM: use at most this many (largest-scale) features
    shortlist_length: int | None = None  # DM: candidates per 2D feature; None: from pair_budget
    pair_budget: int | None = 500_000  # DM: pairs the forest scores per query (spread evenly;
    # None with no shortlist_length: the matcher's validated length)
    # DM: each feature's candidates are at least this share of the searched 3D keypoints, so
    # that the shortlist's recall holds as the map grows (the budget then grows with the map)
    min_shortlist_share: float | None = None
    min_score: float = 0.0  # DM: a selected match needs at least this forest probability
    max_matches: int = 1000  # DM: best-scored one-to-one matches passed to the estimator
    max_per_keypoint: int = 1  # DM: 2D features one 3D keypoint may be matched with
    # DM: only the matches whose 3D keypoints one of the covisible_photos train photos most
    # voted for saw (each match's vote split evenly among the photos that saw its keypoint;
    # covisible_matches); None: every match (the paper's recipe)
    covisible_photos: int | None = 20
    # DM, a cascade: every candidate is scored by the forest's first prefilter_trees trees, and
    # only each feature's prefilter_keep best by that partial score by the whole forest
    # (None: every candidate by the whole forest)
    prefilter_trees: int | None = 4
    prefilter_keep: int = 16
    # DM: the 3D point a match gives P3P + MLESAC (docs/method.md, step 9): "observations",
    # the sparse point of the matched keypoint's training observation nearest to the query's
    # descriptor; "triangulated", the keypoint's position triangulated from its observations;
    # "cloud", the dense cloud's point (the paper's recipe)
    keypoint_positions: Literal["observations", "triangulated", "cloud"] = "observations"
    inlier_threshold_rel: float = 0.006  # inlier threshold as a share of the image's larger side
    inlier_threshold_min_px: float = 4.0  # ... but at least this many pixels
    pose: PoseOptions = field(default_factory=PoseOptions)  # DM: MLESAC and verification
    num_threads: int = 2  # DM: threads of the forest scoring
    fov_bounds: FovBounds | None = None  # DM, a focal length estimated with the pose: its bounds

    def __post_init__(self) -> None:
        if self.keypoint_positions not in KEYPOINT_POSITIONS:
            raise ValueError(
                f"Unknown localize.keypoint_positions: {self.keypoint_positions!r} "
                f"(one of {', '.join(KEYPOINT_POSITIONS)})"
            )

    def threshold_px(self, width: int, height: int) -> float:
        return max(self.inlier_threshold_min_px, self.inlier_threshold_rel * max(width, height))


def pinhole_view(camera: pycolmap.Camera, points2D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted pixel coordinates and the 3x3 K of the camera's pinhole part."""
    K = camera.calibration_matrix()
    if camera.model.name in ("SIMPLE_PINHOLE", "PINHOLE"):
        return np.asarray(points2D, dtype=np.float64), K
    rays = camera.cam_from_img(np.asarray(points2D, dtype=np.float64))
    return (K @ np.c_[rays, np.ones(len(rays))].T).T[:, :2], K


def query_camera(
    name: str, cameras: Mapping[str, Camera] | None, model: Any | None
) -> pycolmap.Camera:
    """The query's intrinsics: cameras.csv where the dataset gives them, else the SfM model's
    estimate for that image (the queries are part of the SfM, docs/method.md)."""
    if cameras is not None and name in cameras:
        return cameras[name].to_pycolmap()
    if model is not None:
        for im in model.images.values():
            if im.name == name:
                return model.cameras[im.camera_id]
    raise InputError(f"No intrinsics for query {name!r}: not in cameras.csv nor in the SfM model")


def query_cameras(
    cameras: str | os.PathLike[str], meta: str | os.PathLike[str], model: str | os.PathLike[str]
) -> Callable[[str], pycolmap.Camera]:
    """:func:`query_camera` over a dataset's files: its ``cameras`` (cameras.csv) where
    ``meta`` (dataset.json) says it has them, else the SfM ``model``, read on first need
    (also for a query that cameras.csv lacks)."""
    known = read_cameras(cameras) if has_file(read_meta(meta), "cameras") else None
    sfm: list[pycolmap.Reconstruction] = []

    def camera_of(name: str) -> pycolmap.Camera:
        if (known is None or name not in known) and not sfm:
            sfm.append(pycolmap.Reconstruction(str(model)))
        return query_camera(name, known, sfm[0] if sfm else None)

    return camera_of


class Localizer(Protocol):
    """What :func:`localize_queries` drives: one query's SIFT and camera in, its result out."""

    def warm_up(self) -> None:
        """One-time set-up before the first timed query."""

    def localize(self, name: str, features: Features2D, camera: pycolmap.Camera) -> QueryResult: ...


def candidates_per_feature(options: LocalizeOptions, features: int, keypoints: int) -> int | None:
    """The shortlist's length for a query of ``features`` features against ``keypoints``
    searched 3D keypoints: ``shortlist_length``, else a fixed forest cost per query
    (``pair_budget`` pairs spread evenly over the features), at least ``min_shortlist_share``
    of the keypoints where that is set, at most all of them; None (the matcher's validated
    length) with neither a length nor a budget."""
    length = options.shortlist_length
    if length is None and options.pair_budget is not None:
        length = max(1, options.pair_budget // max(features, 1))
    if length is not None and options.min_shortlist_share is not None:
        length = max(length, math.ceil(options.min_shortlist_share * keypoints))
    return None if length is None else min(length, keypoints)


def covisible_matches(
    visibility: sparse.csr_matrix, keypoints: np.ndarray, photos: int
) -> np.ndarray:
    """Mask over matches to ``keypoints`` (rows of ``visibility``, the (keypoints, train
    photos) 0/1 matrix of who saw what): each match votes for the train photos that saw its
    keypoint, its one vote split evenly among them, and a match is kept when one of the
    ``photos`` most-voted photos (ties by photo order) saw its keypoint. A query's right
    matches are seen together by the few photos near it; wrong ones spread over the map."""
    seen = visibility[keypoints]
    if seen.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    per_match = np.asarray(seen.sum(axis=1)).ravel()
    weights = np.divide(1.0, per_match, out=np.zeros_like(per_match), where=per_match > 0)
    votes = seen.T @ weights
    top = np.argsort(-votes, kind="stable")[:photos]
    top = top[votes[top] > 0]
    return np.asarray(seen[:, top].sum(axis=1)).ravel() > 0


def best_matches(
    scores: np.ndarray, cand: np.ndarray, min_score: float, max_per_keypoint: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The one-to-one selection of the scored candidates ``cand`` (N, L): the best-scored 3D
    keypoint of each 2D feature, at least ``min_score``, and each 3D keypoint with at most
    ``max_per_keypoint`` 2D features (best first). Returns each feature's best score and
    keypoint (N,) and the features kept, best first."""
    n = cand.shape[0]
    best = np.argmax(scores, axis=1)
    s = scores[np.arange(n), best]
    kp = cand[np.arange(n), best]
    keep = np.flatnonzero(s >= min_score)
    keep = keep[np.argsort(-s[keep], kind="stable")]
    # a stable sort by keypoint keeps the score order inside each keypoint's group
    by_kp = np.argsort(kp[keep], kind="stable")
    sk = kp[keep][by_kp]
    start = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    rank = np.empty(keep.size, dtype=np.int64)
    rank[by_kp] = np.arange(sk.size) - np.repeat(start, np.diff(np.r_[start, sk.size]))
    return s, kp, keep[rank < max_per_keypoint]


class DescriptorMatcherLocalizer:
    """The paper's method: 2D SIFT against the map's 3D keypoints through the trained forest."""

    def __init__(self, matcher: Matcher, points3D: np.ndarray, desc3d: np.ndarray,
                 options: LocalizeOptions) -> None:  # fmt: skip
        self.matcher = matcher
        searched = getattr(matcher, "searched", None)  # what its shortlist holds
        keep = slice(None) if searched is None else searched
        self.desc3d = np.asarray(desc3d, dtype=np.float32)[keep]
        self.options = options
        where = options.keypoint_positions
        if where != "cloud" and getattr(matcher, "positions", None) is None:
            raise InputError(
                f"localize.keypoint_positions {where} needs a matcher with the keypoints' "
                "triangulated positions (rerun train_pairs and train_matcher), or cloud"
            )
        if where == "observations" and getattr(matcher.shortlist, "points", None) is None:
            raise InputError(
                "localize.keypoint_positions observations needs the observation shortlist "
                "(matcher.shortlist observations) with its points; triangulated or cloud "
                "work with any shortlist"
            )
        # each keypoint's own position: the cloud's, or triangulated from its observations
        cloud = np.asarray(points3D, dtype=np.float64)[keep]
        self.points3D = cloud if where == "cloud" else np.asarray(matcher.positions, np.float64)
        # the cameras found by localize(..., estimate_focal=True), by query name
        self.estimated_cameras: dict[str, Camera] = {}

    def warm_up(self) -> None:
        """Compile the forest kernel before the first timed query."""
        self.matcher.warm_up()

    def score(self, d2: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The forest's probabilities of the (N, L) candidate pairs of the 2D descriptors
        ``d2``, and the candidates they are of: all of them, or with the cascade of
        ``prefilter_trees`` the ``prefilter_keep`` best per feature by the partial score of
        those trees, scored by the whole forest (the partial sum reused). The first stage's
        walks stop at the leaves (``early_exit``: most candidates end at shallow leaves)."""
        o = self.options
        threads = o.num_threads
        first = o.prefilter_trees
        m = self.matcher
        if first is None or o.prefilter_keep >= cand.shape[1] or first >= m.compiled.num_trees:
            return m.score_candidates(self.desc3d, d2, cand, threads=threads), cand
        total = m.compiled.num_trees
        part = m.score_candidates(
            self.desc3d, d2, cand, threads=threads, trees=slice(0, first), early_exit=True
        )
        keep = o.prefilter_keep
        top = np.argpartition(-part, keep - 1, axis=1)[:, :keep]
        # the kept candidates in their shortlist order (a stable, repeatable layout)
        top.sort(axis=1)
        kept = np.take_along_axis(cand, top, axis=1)
        rest = m.score_candidates(self.desc3d, d2, kept, threads=threads, trees=slice(first, None))
        head = np.take_along_axis(part, top, axis=1).astype(np.float64)
        full = (head * first + rest.astype(np.float64) * (total - first)) / total
        return full.astype(np.float32), kept

    def match_points(self, keypoints: np.ndarray, nearest: np.ndarray | None) -> np.ndarray:
        """(M, 3) the 3D points of the matches to ``keypoints`` (indices into the searched
        keypoints): with ``nearest`` (each match's row of the observation shortlist's
        :meth:`~descloc.matching.shortlist.ObservationShortlist.search`) the sparse point of
        its nearest observation of its keypoint, else (or where the row has none of it) the
        keypoint's own position (:attr:`points3D`)."""
        own = self.points3D[keypoints]
        if nearest is None:
            return own
        seen = self.matcher.shortlist.nearest_points(nearest, keypoints)
        return np.where(np.isfinite(seen).all(axis=1)[:, None], seen, own)

    def localize(
        self,
        name: str,
        features: Features2D,
        camera: pycolmap.Camera,
        *,
        estimate_focal: bool = False,
    ) -> QueryResult:
        """The query's pose; with ``estimate_focal`` the pose and the focal length together,
        ``camera`` (SIMPLE_PINHOLE) only the start of the focal search
        (:func:`~descloc.localization.intrinsics.estimate_focal_pose`), the camera found kept
        in :attr:`estimated_cameras`."""
        o = self.options
        timing: dict[str, float] = {}
        t0 = time.perf_counter()
        idx = np.arange(len(features))
        if o.max_query_features is not None and idx.size > o.max_query_features:
            idx = np.sort(np.argsort(-features.scales, kind="stable")[: o.max_query_features])
        d2 = features.descriptors[idx]
        length = candidates_per_feature(o, len(d2), len(self.desc3d))
        if o.keypoint_positions == "observations":
            cand, nearest = self.matcher.shortlist.search(d2, length)
        else:
            cand, nearest = self.matcher.shortlist.candidates(d2, length), None
        n, ell = cand.shape
        t1 = time.perf_counter()
        timing["shortlist"] = t1 - t0
        scores, cand = self.score(d2, cand)
        t2 = time.perf_counter()
        timing["forest"] = t2 - t1
        pairs_scored = n * ell
        s, kp, keep = best_matches(scores, cand, o.min_score, o.max_per_keypoint)
        if o.covisible_photos is not None:
            if self.matcher.visibility is None:
                raise ValueError("localize.covisible_photos needs a matcher with visibility")
            keep = keep[covisible_matches(self.matcher.visibility, kp[keep], o.covisible_photos)]
        keep = keep[: o.max_matches]
        X = self.match_points(kp[keep], None if nearest is None else nearest[keep])
        pts2d, K = pinhole_view(camera, features.points2D[idx[keep]])
        pose_opts = replace(o.pose, inlier_threshold_px=o.threshold_px(camera.width, camera.height))
        if estimate_focal:
            from descloc.localization.intrinsics import estimate_focal_pose

            guess = Camera(
                model=camera.model.name,
                width=int(camera.width),
                height=int(camera.height),
                params=tuple(map(float, camera.params)),
            )
            res, found = estimate_focal_pose(
                pts2d, X, guess, scores=s[keep], options=pose_opts,
                bounds=o.fov_bounds,
            )  # fmt: skip
            if found is not None:
                self.estimated_cameras[name] = found
        else:
            res = estimate_pose(
                pts2d, X, K, (camera.width, camera.height),
                scores=s[keep], options=pose_opts,
            )  # fmt: skip
        timing["pose"] = time.perf_counter() - t2
        mask = np.asarray(res.inliers, dtype=bool) if res.registered else np.zeros(0, bool)
        return QueryResult.of_pose(
            name,
            res,
            matches=int(keep.size),
            timing=timing,
            pairs_scored=pairs_scored,
            inlier_points2D=features.points2D[idx[keep]][mask] if mask.size else None,
            inlier_points3D=X[mask] if mask.size else None,
        )


class BaselineLocalizer:
    """COLMAP alone: query SIFT against the sparse model's train descriptors."""

    def __init__(self, index: BaselineIndex, options: BaselineOptions) -> None:
        self.index = index
        self.options = options

    def warm_up(self) -> None:
        """Nothing to prepare: the index is loaded."""

    def localize(self, name: str, features: Features2D, camera: pycolmap.Camera) -> QueryResult:
        from descloc.localization.sfm_baseline import localize_baseline

        r = localize_baseline(self.index, features, camera, self.options)
        return QueryResult.of_pose(name, r, matches=r.num_matches, timing=dict(r.seconds))


def localize_queries(
    localizer: Localizer,
    *,
    image_dir: Path,
    names: list[str],
    cameras: Mapping[str, Camera] | None,
    model: Any | None,
    options: LocalizeOptions,
) -> list[QueryResult]:
    """Localize each query ``image_dir/name`` with the intrinsics :func:`query_camera` gives;
    an exception is recorded in that query's result, the rest go on."""
    return localize_files(
        localizer,
        [(name, Path(image_dir) / name) for name in names],
        camera_of=lambda name: query_camera(name, cameras, model),
        options=options,
    )


def localize_files(
    localizer: Localizer,
    queries: Sequence[tuple[str, Path]],
    *,
    camera_of: Callable[[str], pycolmap.Camera],
    options: LocalizeOptions,
    report: Callable[[QueryResult], None] | None = None,
    estimate_focal: Collection[str] = (),
) -> list[QueryResult]:
    """Localize each query ``(name, path)`` with the intrinsics ``camera_of(name)``; an
    exception is recorded in that query's result, the rest go on. A query's ``seconds`` is
    everything after its image is read (SIFT and the localizer); ``report`` is called with
    each result as it is done. The queries named in ``estimate_focal`` have their focal
    length estimated with the pose, from ``camera_of(name)`` (the Descriptor-Matcher only)."""
    if estimate_focal and not isinstance(localizer, DescriptorMatcherLocalizer):
        raise InputError("the focal length is estimated with the pose by descriptor_matcher only")
    out = []
    sift = SiftExtractor(options.sift)
    localizer.warm_up()  # one-time set-up (kernel compilation), not a query's time
    for name, path in queries:
        t_read = t0 = time.perf_counter()
        try:
            camera = camera_of(name)
            bitmap = sift.read(Path(path))
            t0 = time.perf_counter()  # a query's time: everything after its image is read
            feats = sift.extract(bitmap)
            t1 = time.perf_counter()
            if name in estimate_focal:
                r = localizer.localize(name, feats, camera, estimate_focal=True)  # type: ignore[call-arg]
            else:
                r = localizer.localize(name, feats, camera)
            r.timing = {"read": t0 - t_read, "sift": t1 - t0, **r.timing}
            r.features = feats  # a refiner reuses them (rule localize_chunk writes them)
        except Exception as err:  # noqa: BLE001  (recorded in the row; the others go on)
            logger.error("%s: %s\n%s", name, err, traceback.format_exc())
            r = QueryResult(image=name, registered=False, reason=f"error: {err}")
        r.seconds = time.perf_counter() - t0
        logger.info(
            "%s: %s, %d inliers / %d matches, %.2f s %s%s",
            name,
            "registered" if r.registered else "NOT registered",
            r.inliers,
            r.matches,
            r.seconds,
            {k: round(v, 2) for k, v in r.timing.items()},
            f" ({r.reason})" if r.reason else "",
        )
        if report is not None:
            report(r)
        out.append(r)
    return out


def sift_options(params: Mapping[str, Any], *, threads: int, first_octave: int = -1) -> SiftOptions:
    """The query SIFT settings (the sparse stage's) from ``params`` (section sparse); the
    Descriptor-Matcher's may start at a later octave (``first_octave``, its
    localize.sift_first_octave), the SfM baseline's is the sparse stage's own."""
    sp = params["sparse"]
    return SiftOptions(
        max_image_size=sp["max_image_size"],
        max_num_features=sp["max_num_features"],
        first_octave=first_octave,
        num_threads=threads,
    )


def localize_options(params: Mapping[str, Any], *, threads: int, seed: int) -> LocalizeOptions:
    """LocalizeOptions of the Descriptor-Matcher from a dataset's validated ``params``
    (sections sparse and localize)."""
    lo = dict(params["localize"])
    pose = PoseOptions(**lo.pop("pose"), seed=seed)
    lo.pop("chunks", None)
    lo.pop("baseline", None)
    first_octave = lo.pop("sift_first_octave")
    return LocalizeOptions(
        sift=sift_options(params, threads=threads, first_octave=first_octave),
        pose=pose,
        num_threads=threads,
        **lo,
    )


def baseline_localize_options(
    params: Mapping[str, Any], *, threads: int, seed: int
) -> LocalizeOptions:
    """LocalizeOptions of the SfM baseline's queries: the sparse stage's own SIFT (the rest of
    LocalizeOptions is the Descriptor-Matcher's)."""
    return LocalizeOptions(sift=sift_options(params, threads=threads))


def baseline_options(params: Mapping[str, Any], *, threads: int, seed: int) -> BaselineOptions:
    """BaselineOptions from a dataset's validated ``params`` (section localize.baseline)."""
    from descloc.localization.sfm_baseline import BaselineOptions

    return BaselineOptions(**params["localize"]["baseline"], num_threads=threads, seed=seed)
