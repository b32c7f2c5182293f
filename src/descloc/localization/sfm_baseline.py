"""The SfM baseline localizer, as a COLMAP user would run it: 2D-3D matching of a query's SIFT
against the train observations of the sparse model's points, then COLMAP's absolute pose.

Index (:class:`BaselineIndex`): one entry per **train observation** of every sparse point that
keeps at least ``min_track_length`` train observations (query observations are dropped, so
points that exist only through a query do not take part): its SIFT descriptor from the sparse
stage's ``database.db`` (float32, L2) labelled with the point's row. ``index="hnsw"`` (default)
is a faiss ``IndexHNSWFlat``; ``index="exact"`` a faiss ``IndexFlatL2`` (brute force, BLAS).
The HNSW graph is built single-threaded with its level generator seeded by ``seed``, so the
index (and every match) is a function of the inputs and the seed (tested byte for byte).

Matching (:meth:`BaselineIndex.match`): each query descriptor takes its ``k`` nearest
observations. The ratio test (Lowe) compares the nearest one with the nearest observation of a
**different** 3D point: a point's observations are near-duplicates of one another, so the
plain second neighbour would reject almost every correct match. When all ``k`` neighbours see
the nearest point, the farthest of them is a lower bound of the other point's distance: a match
that passes against the bound is kept (it would pass against the true distance); one that does
not is searched again with 4k neighbours (up to ``MAX_K``), so long tracks do not reject good
matches (on the synthetic scene, 72 train images, 2-3% of the descriptors need that second,
64-neighbour search; none on herzjesu25). Then one-to-one as in COLMAP: a 3D point claimed by
several query keypoints keeps the one with the smallest descriptor distance (ties: the lowest
keypoint index); the others are dropped, not re-assigned to their second choice.

Default index: HNSW (M 16, efConstruction 80, efSearch 32). Its poses differ from exact
search's by at most 0.2 mm / 0.001 deg on every query of the synthetic scene, herzjesu25 and
templering, at a fraction of the time per query (docs/performance.md has the measurements);
``exact`` suits tiny models or a reference run.

Pose: ``pycolmap.estimate_and_refine_absolute_pose`` (P3P LO-RANSAC + nonlinear refinement),
inlier threshold ``max_error_px`` in COLMAP pixels (top-left pixel centre at (0.5, 0.5)),
RANSAC seeded with ``seed``. A query is registered when the pose has at least ``min_inliers``
inliers (docs/method.md, step 9); otherwise the result says why. Poses are world-to-camera,
``x_cam = R x + t`` (docs/conventions.md), in the sparse model's frame (the ground-truth frame
where the dataset has one).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import faiss
import numpy as np
import pycolmap

from descloc.matching.train_pairs import train_tracks
from descloc.sfm.sift import Features2D, read_database_features
from descloc.utils.ann import faiss_threads, seeded_hnsw
from descloc.utils.io import write_npz

logger = logging.getLogger(__name__)

IndexKind = Literal["hnsw", "exact"]
INDEXES: tuple[IndexKind, ...] = get_args(IndexKind)
FORMAT_VERSION = 1
MAX_K = 1024  # deepest search for another point's nearest observation


@dataclass(kw_only=True)
class BaselineOptions:
    """Options of :class:`BaselineIndex` and :func:`localize_baseline`."""

    ratio: float = 0.8  # Lowe's ratio test: nearest / nearest of another 3D point below this
    index: IndexKind = "hnsw"  # "hnsw" (faiss HNSW, approximate) or "exact" (faiss brute force)
    k: int = 16  # neighbours searched per query descriptor (to find another point's nearest)
    hnsw_m: int = 16  # HNSW graph degree
    ef_construction: int = 80  # HNSW build beam width (build time grows with it)
    ef_search: int = 32  # HNSW search beam width (at least k)
    min_track_length: int = 2  # train observations a sparse point needs to be indexed
    max_error_px: float = 12.0  # RANSAC inlier threshold for estimate_and_refine_absolute_pose
    min_inlier_ratio: float = 0.01  # RANSAC's lowest expected inlier ratio (bounds its trials)
    max_num_trials: int = 10_000  # RANSAC trials at most
    min_inliers: int = 12  # registered when at least this many inliers
    num_threads: int = 2  # faiss search threads (the RANSAC runs on one: _estimation_options)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.index not in INDEXES:
            raise ValueError(f"baseline.index must be one of {INDEXES}, got {self.index!r}")
        if not 0 < self.ratio <= 1:
            raise ValueError(f"baseline.ratio must lie in (0, 1], got {self.ratio}")
        if self.k < 2:
            raise ValueError(f"baseline.k must be >= 2, got {self.k}")
        if self.hnsw_m < 2 or self.ef_construction < 1 or self.ef_search < 1:
            raise ValueError("baseline: hnsw_m must be >= 2, ef_construction/ef_search >= 1")
        if self.min_track_length < 1:
            raise ValueError("baseline.min_track_length must be >= 1")
        if not self.max_error_px > 0:
            raise ValueError(f"baseline.max_error_px must be > 0, got {self.max_error_px}")
        if not 0 < self.min_inlier_ratio <= 1:
            raise ValueError("baseline.min_inlier_ratio must lie in (0, 1]")
        if self.max_num_trials < 1 or self.min_inliers < 3 or self.num_threads < 1:
            raise ValueError("baseline: max_num_trials, num_threads >= 1 and min_inliers >= 3")


def _make_index(descriptors: np.ndarray, options: BaselineOptions) -> faiss.Index:
    """The faiss index over float32 descriptors; the HNSW build is single-threaded and seeded."""
    d = descriptors.shape[1]
    if options.index == "exact":
        index = faiss.IndexFlatL2(d)
        index.add(descriptors)
        return index
    return seeded_hnsw(descriptors, m=options.hnsw_m, ef_construction=options.ef_construction,
                       seed=options.seed)  # fmt: skip


@dataclass
class BaselineIndex:
    """Train-observation descriptors -> sparse points: (M, 3) positions, their COLMAP ids, the
    (N,) point row of every indexed observation and the faiss index over its descriptors."""

    points3D: np.ndarray  # (M, 3) float64, model (ground-truth) frame
    point_ids: np.ndarray  # (M,) int64 COLMAP point3D ids
    obs_point: np.ndarray  # (N,) int64 row into points3D of each indexed descriptor
    index: faiss.Index
    options: BaselineOptions
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.obs_point.size)

    @staticmethod
    def from_descriptors(
        points3D: np.ndarray,
        obs_point: np.ndarray,
        descriptors: np.ndarray,
        options: BaselineOptions,
        *,
        point_ids: np.ndarray | None = None,
        meta: dict[str, Any] | None = None,
    ) -> BaselineIndex:
        """The index over ``descriptors`` (N, 128), row i an observation of point
        ``obs_point[i]`` of ``points3D`` (M, 3)."""
        points3D = np.asarray(points3D, dtype=np.float64).reshape(-1, 3)
        obs_point = np.asarray(obs_point, dtype=np.int64).reshape(-1)
        desc = np.ascontiguousarray(descriptors, dtype=np.float32)
        if desc.ndim != 2 or desc.shape[0] != obs_point.size:
            raise ValueError(
                f"baseline: {desc.shape} descriptors for {obs_point.size} observations"
            )
        if obs_point.size and (obs_point.min() < 0 or obs_point.max() >= points3D.shape[0]):
            raise ValueError("baseline: obs_point indexes outside points3D")
        ids = np.arange(points3D.shape[0]) if point_ids is None else np.asarray(point_ids)
        start = time.perf_counter()
        index = _make_index(desc, options)
        meta = {**(meta or {}), "build_seconds": time.perf_counter() - start}
        return BaselineIndex(points3D, ids.astype(np.int64), obs_point, index, options, meta)

    @staticmethod
    def build(
        model_dir: Path, database: Path, train: set[str], options: BaselineOptions
    ) -> BaselineIndex:
        """Every train observation's descriptor (from ``database``) -> its 3D point (from the
        COLMAP model in ``model_dir``); points with fewer than ``min_track_length`` train
        observations are left out."""
        model_dir, database = Path(model_dir), Path(database)
        if not model_dir.is_dir():
            raise FileNotFoundError(f"No sparse model at {model_dir}")
        rec = pycolmap.Reconstruction(str(model_dir))
        tracks = train_tracks(rec, set(train), min_observations=options.min_track_length)
        if tracks.points3D.shape[0] == 0:
            raise ValueError(
                f"{model_dir}: no sparse point has {options.min_track_length} train observations"
            )
        feats = read_database_features(database, tracks.image_names)
        desc = np.zeros((tracks.obs_point.size, 128), dtype=np.uint8)
        for i, name in enumerate(tracks.image_names):
            sel = np.flatnonzero(tracks.obs_image == i)
            desc[sel] = feats[name].descriptors[tracks.obs_idx[sel]]
        index = BaselineIndex.from_descriptors(
            tracks.points3D,
            tracks.obs_point,
            desc,
            options,
            point_ids=tracks.point_ids,
            meta={
                "model": str(model_dir),
                "database": str(database),
                "train_images": len(tracks.image_names),
            },
        )
        logger.info(
            "baseline index: %d observations of %d points from %d train images (%s, %.1f s)",
            len(index),
            tracks.points3D.shape[0],
            len(tracks.image_names),
            options.index,
            index.meta["build_seconds"],
        )
        return index

    def save(self, path: Path) -> Path:
        """One ``.npz`` (arrays, the serialised faiss index, the options), written atomically."""
        path = Path(path)
        blob = faiss.serialize_index(self.index)
        header = {"version": FORMAT_VERSION, "options": asdict(self.options), "meta": self.meta}
        return write_npz(
            path,
            points3D=self.points3D,
            point_ids=self.point_ids,
            obs_point=self.obs_point,
            faiss_index=np.asarray(blob, dtype=np.uint8),
            header=np.array(json.dumps(header, sort_keys=True)),
        )

    @staticmethod
    def load(path: Path) -> BaselineIndex:
        """The index :meth:`save` wrote."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"No baseline index at {path}")
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            if header.get("version") != FORMAT_VERSION:
                raise ValueError(f"{path}: baseline index format {header.get('version')!r}")
            index = faiss.deserialize_index(np.ascontiguousarray(z["faiss_index"]))
            return BaselineIndex(
                z["points3D"],
                z["point_ids"],
                z["obs_point"],
                index,
                BaselineOptions(**header["options"]),
                header["meta"],
            )

    def descriptors(self) -> np.ndarray:
        """(N, 128) float32: the indexed descriptor of every observation, in row order (the
        faiss index's own copy: HNSW and flat indexes keep the vectors)."""
        return np.asarray(self.index.reconstruct_n(0, self.index.ntotal), dtype=np.float32)

    def search(
        self, descriptors: np.ndarray, k: int, options: BaselineOptions | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Squared L2 distances and observation rows (-1: none) of the ``k`` nearest indexed
        descriptors of each of ``descriptors`` (Q, 128); ef_search and threads from
        ``options`` (default: the build options)."""
        options = options or self.options
        q = np.ascontiguousarray(np.asarray(descriptors).reshape(-1, 128), dtype=np.float32)
        k = max(1, min(int(k), len(self)))
        if q.shape[0] == 0 or len(self) == 0:
            return np.zeros((q.shape[0], k), np.float32), np.full((q.shape[0], k), -1, np.int64)
        if isinstance(self.index, faiss.IndexHNSW):
            self.index.hnsw.efSearch = max(options.ef_search, k)
        with faiss_threads(options.num_threads):
            dist, rows = self.index.search(q, k)
        return dist, rows

    def _nearest_two(
        self, q: np.ndarray, k: int, options: BaselineOptions
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per query row: the nearest observation's point (-1: none) and squared distance, the
        squared distance of the nearest observation of another point (or a lower bound of it)
        and whether that distance is exact (False: only a bound, all k neighbours saw the
        nearest point)."""
        dist, rows = self.search(q, k, options)
        n = dist.shape[0]
        valid = rows >= 0
        dist = np.where(valid, dist, np.inf)
        label = np.where(valid, self.obs_point[np.where(valid, rows, 0)], -1)
        best, d1 = label[:, 0], dist[:, 0]
        other = valid & (label != best[:, None])
        has_other = other.any(axis=1)
        d2 = dist[np.arange(n), np.argmax(other, axis=1)]
        # all neighbours see one point: the farthest of them bounds the other point's distance
        # from below, unless they are the whole index (then there is no other point)
        n_valid = valid.sum(axis=1)
        whole = n_valid >= len(self)
        bound = np.where(whole, np.inf, dist[np.arange(n), np.maximum(n_valid - 1, 0)])
        return best, d1, np.where(has_other, d2, bound), has_other | whole

    def match(
        self, descriptors: np.ndarray, options: BaselineOptions | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(query keypoint index, 3D point row) of the matches that pass the ratio test against
        another point's nearest observation, one-to-one (see the module's docstring); the
        query-time fields (ratio, k, ef_search, num_threads) come from ``options``, by default
        the build options."""
        options = options or self.options
        empty = np.zeros(0, dtype=np.int64)
        q = np.ascontiguousarray(np.asarray(descriptors).reshape(-1, 128), dtype=np.float32)
        if q.shape[0] == 0 or len(self) == 0:
            return empty, empty
        r2 = options.ratio**2  # distances are squared: d1 < r d2  <=>  d1^2 < r^2 d2^2
        best, d1, d2, exact = self._nearest_two(q, options.k, options)
        # rows whose k neighbours all see one point and fail against the bound: search deeper
        k = options.k
        undecided = np.flatnonzero(~exact & ~(d1 < r2 * d2))
        while undecided.size and k < min(MAX_K, len(self)):
            k = min(4 * k, MAX_K)
            b, e1, e2, ex = self._nearest_two(q[undecided], k, options)
            best[undecided], d1[undecided], d2[undecided], exact[undecided] = b, e1, e2, ex
            undecided = undecided[~ex & ~(e1 < r2 * e2)]
        keep = (best >= 0) & (d1 < r2 * d2)
        qi = np.flatnonzero(keep)
        if qi.size == 0:
            return empty, empty
        p = best[qi].astype(np.int64)
        # one-to-one: each 3D point keeps its nearest query descriptor (ties: lowest index)
        order = np.lexsort((qi, d1[qi], p))
        first = np.ones(order.size, dtype=bool)
        first[1:] = p[order][1:] != p[order][:-1]
        chosen = np.sort(order[first])
        return qi[chosen].astype(np.int64), p[chosen]


@dataclass
class BaselineResult:
    """Outcome of :func:`localize_baseline`; the pose fields are None unless ``registered``."""

    registered: bool
    cam_from_world_R: np.ndarray | None  # (3, 3) world-to-camera rotation
    cam_from_world_t: np.ndarray | None  # (3,) world-to-camera translation
    num_inliers: int
    num_matches: int  # 2D-3D matches after the ratio test and one-to-one
    seconds: dict[str, float]  # {"match": ..., "pose": ...}
    reason: str  # '' when registered, else why not
    inliers: np.ndarray | None = None  # (num_matches,) bool RANSAC inlier mask, if a pose came
    matches: tuple[np.ndarray, np.ndarray] | None = None  # (keypoint index, 3D point row)


def _estimation_options(options: BaselineOptions) -> pycolmap.AbsolutePoseEstimationOptions:
    est = pycolmap.AbsolutePoseEstimationOptions()
    est.estimate_focal_length = False
    est.ransac.max_error = float(options.max_error_px)
    est.ransac.min_inlier_ratio = float(options.min_inlier_ratio)
    est.ransac.max_num_trials = int(options.max_num_trials)
    est.ransac.random_seed = int(options.seed)
    # one thread: COLMAP's parallel RANSAC is not repeatable on a loaded machine (measured:
    # with 2 threads beside two busy processes, one of six synthetic queries moved in the 7th
    # digit in 3 of 4 runs; with 1, 4 of 4 equal the quiet run), and the pose is ~0.02 s
    est.ransac.num_threads = 1
    return est


def localize_baseline(
    index: BaselineIndex,
    features: Features2D,
    camera: pycolmap.Camera,
    options: BaselineOptions,
) -> BaselineResult:
    """Match ``features`` to the index (query-time fields from ``options``), then COLMAP's
    LO-RANSAC P3P + refinement; a query that cannot be localized is reported, never raised."""
    start = time.perf_counter()
    kp, pt = index.match(features.descriptors, options)
    seconds = {"match": time.perf_counter() - start, "pose": 0.0}
    num_matches = int(kp.size)

    def failed(reason: str, num_inliers: int = 0, mask: np.ndarray | None = None) -> BaselineResult:
        return BaselineResult(
            False, None, None, num_inliers, num_matches, seconds, reason, mask, (kp, pt)
        )

    if num_matches < max(options.min_inliers, 4):
        return failed(f"{num_matches} matches < {max(options.min_inliers, 4)}")
    points2D = features.points2D[kp].astype(np.float64)
    points3D = index.points3D[pt].astype(np.float64)
    start = time.perf_counter()
    out = pycolmap.estimate_and_refine_absolute_pose(
        points2D,
        points3D,
        camera,
        estimation_options=_estimation_options(options),
        refinement_options=pycolmap.AbsolutePoseRefinementOptions(),
    )
    seconds["pose"] = time.perf_counter() - start
    if out is None:
        return failed("RANSAC found no pose")
    mask = out.get("inlier_mask")
    mask = np.asarray(mask, dtype=bool).reshape(-1) if mask is not None else None
    num_inliers = int(out["num_inliers"])
    if num_inliers < options.min_inliers:
        return failed(f"{num_inliers} inliers < {options.min_inliers}", num_inliers, mask)
    pose = out["cam_from_world"]
    return BaselineResult(
        True,
        np.asarray(pose.rotation.matrix(), dtype=np.float64),
        np.asarray(pose.translation, dtype=np.float64).reshape(3),
        num_inliers,
        num_matches,
        seconds,
        "",
        mask,
        (kp, pt),
    )


__all__ = [
    "BaselineIndex",
    "BaselineOptions",
    "BaselineResult",
    "localize_baseline",
]
