"""Training pairs for the Descriptor-Matcher: ζ-matching (paper eq. 4) of 3D keypoints with the
sparse model's points, positives through the tracks, negatives farther apart than β.

Decision: "sparse points built without query images" are the model's points with their query
observations removed and at least ``min_train_observations`` train observations left; their
positions come from the joint bundle adjustment (the queries only add constraints)."""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import pycolmap
from scipy.spatial import cKDTree

from descloc.errors import InputError, MissingInputError
from descloc.features3d.features import Features3D
from descloc.matching.positions import Observations, TriangulationOptions, triangulate_keypoints
from descloc.sfm.sift import read_database_features
from descloc.utils.io import read_json, write_json, write_npz

logger = logging.getLogger(__name__)


PairsUnits = Literal["features", "spacing", "absolute"]


@dataclass(kw_only=True)
class PairsOptions:
    """Options of :func:`build_training_pairs`; α and β are multiples of the 3D features' own
    unit (``units`` features: the footprint unit or h, whichever they were computed in), of
    the map's spacing h (spacing) or map units (absolute)."""

    units: PairsUnits = "features"
    alpha: float = 3.0  # ζ: a 3D keypoint pairs with every sparse point closer than α
    beta: float = 50.0  # negatives: 3D keypoint and 2D observation's point farther than β
    negative_ratio: float = 8.0  # negatives per positive
    min_train_observations: int = 2  # sparse points need this many train observations
    # a keypoint's position triangulated from its positives (descloc.matching.positions)
    triangulation_max_error_px: float = 2.0  # an observation's reprojection error, inliers
    triangulation_min_angle_deg: float = 2.0  # the inliers' rays must span this angle
    triangulation_min_photos: int = 2  # inliers from this many train photos
    seed: int = 0

    def __post_init__(self) -> None:
        if self.units not in get_args(PairsUnits):
            raise ValueError(f"Unknown units: {self.units!r} (features, spacing or absolute)")
        if not 0 < self.alpha < self.beta:
            raise ValueError(f"pairs: need 0 < alpha < beta, got {self.alpha}, {self.beta}")
        if self.negative_ratio < 0:
            raise ValueError(f"train_pairs.negative_ratio must be >= 0, got {self.negative_ratio}")
        if self.min_train_observations < 1:
            raise ValueError("train_pairs.min_train_observations must be >= 1")
        self.triangulation()  # its checks

    def triangulation(self) -> TriangulationOptions:
        return TriangulationOptions(
            max_error_px=self.triangulation_max_error_px,
            min_angle_deg=self.triangulation_min_angle_deg,
            min_photos=self.triangulation_min_photos,
        )


@dataclass
class SparseTracks:
    """Sparse points with train observations: (M, 3) positions, point ids, and the flat list of
    observations (obs_point: row into positions, obs_image: image name index, obs_idx: 2D
    keypoint index in that image)."""

    points3D: np.ndarray
    point_ids: np.ndarray
    obs_point: np.ndarray
    obs_image: np.ndarray
    obs_idx: np.ndarray
    image_names: list[str]


def train_tracks(
    rec: pycolmap.Reconstruction, train: set[str], *, min_observations: int
) -> SparseTracks:
    """The model's points restricted to their train observations (>= ``min_observations``)."""
    names = sorted(im.name for im in rec.images.values() if im.has_pose and im.name in train)
    index = {n: i for i, n in enumerate(names)}
    image_of = {im.image_id: index.get(im.name, -1) for im in rec.images.values()}
    pos, ids, op, oi, ox = [], [], [], [], []
    for pid, p in rec.points3D.items():
        obs = [
            (image_of[e.image_id], e.point2D_idx)
            for e in p.track.elements
            if image_of.get(e.image_id, -1) >= 0
        ]
        if len(obs) < min_observations:
            continue
        row = len(pos)
        pos.append(p.xyz)
        ids.append(pid)
        for i, k in obs:
            op.append(row)
            oi.append(i)
            ox.append(k)
    return SparseTracks(
        np.asarray(pos, dtype=np.float64).reshape(-1, 3),
        np.asarray(ids, dtype=np.int64),
        np.asarray(op, dtype=np.int64),
        np.asarray(oi, dtype=np.int32),
        np.asarray(ox, dtype=np.int64),
        names,
    )


def _reprojection(
    rec: pycolmap.Reconstruction, names: list[str], image: np.ndarray, xyz: np.ndarray
) -> np.ndarray:
    """Pixel positions of ``xyz`` (M, 3) in images ``names[image]`` with the model's poses."""
    by_name = {im.name: im for im in rec.images.values()}
    out = np.full((xyz.shape[0], 2), np.nan)
    for i in np.unique(image):
        im = by_name[names[i]]
        sel = np.flatnonzero(image == i)
        cam = rec.cameras[im.camera_id]
        pose = im.cam_from_world()
        pc = (pose.rotation.matrix() @ xyz[sel].T).T + pose.translation
        front = pc[:, 2] > 0
        uv = np.full((sel.size, 2), np.nan)
        if front.any():
            uv[front] = cam.img_from_cam(pc[front])
        out[sel] = uv
    return out


def _positives(
    kp: np.ndarray, tracks: Any, alpha: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ζ (eq. 4): every (3D keypoint, sparse point) closer than ``alpha`` (the keypoint of
    each), and through the point's track one positive per train observation: its keypoint
    and observation."""
    sparse_tree = cKDTree(tracks.points3D)
    near = sparse_tree.query_ball_point(kp, alpha)
    zeta_kp = np.repeat(np.arange(kp.shape[0]), [len(n) for n in near])
    zeta_pt = np.concatenate([np.asarray(n, dtype=np.int64) for n in near] + [np.zeros(0, int)])
    order = np.argsort(tracks.obs_point, kind="stable")
    starts = np.searchsorted(tracks.obs_point[order], np.arange(tracks.points3D.shape[0]))
    ends = np.searchsorted(tracks.obs_point[order], np.arange(tracks.points3D.shape[0]), "right")
    lens = ends[zeta_pt] - starts[zeta_pt]
    pos_kp = np.repeat(zeta_kp, lens)
    offs = np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens)
    return zeta_kp, pos_kp, order[np.repeat(starts[zeta_pt], lens) + offs]


def _negatives(
    kp: np.ndarray, tracks: Any, beta: float, n_neg: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``n_neg`` negatives: a random 3D keypoint and a random train observation farther apart
    than ``beta`` (fewer, warned of, where 100 draws do not find them)."""
    neg_kp_parts, neg_obs_parts, have = [], [], 0
    for _ in range(100):
        if have >= n_neg:
            break
        m = max(2 * (n_neg - have), 1024)
        ck = rng.integers(0, kp.shape[0], m)
        co = rng.integers(0, tracks.obs_point.size, m)
        d = np.linalg.norm(kp[ck] - tracks.points3D[tracks.obs_point[co]], axis=1)
        ok = d > beta
        neg_kp_parts.append(ck[ok])
        neg_obs_parts.append(co[ok])
        have += int(ok.sum())
    neg_kp = np.concatenate(neg_kp_parts + [np.zeros(0, int)])[:n_neg]
    neg_obs = np.concatenate(neg_obs_parts + [np.zeros(0, int)])[:n_neg]
    if neg_kp.size < n_neg:
        logger.warning("pairs: only %d of %d negatives are farther than beta", neg_kp.size, n_neg)
    return neg_kp, neg_obs


def build_training_pairs(
    *,
    features: Features3D,
    model_dir: Path,
    database: Path,
    train: set[str],
    options: PairsOptions,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """ζ-matching positives and β negatives: arrays for ``pairs.npz`` and the report.

    Long: the arrays of pairs.npz and the report's diagnostics assembled from the positives
    and negatives (:func:`_positives`, :func:`_negatives`), which share every index array.
    """
    rec = pycolmap.Reconstruction(str(model_dir))
    tracks = train_tracks(rec, train, min_observations=options.min_train_observations)
    if tracks.points3D.shape[0] == 0:
        raise ValueError(
            f"{model_dir}: no sparse point has {options.min_train_observations} train observations"
        )
    h = float(features.meta["spacing"])
    if options.units == "features" and "unit" not in features.meta:
        raise InputError("the 3D features do not say their unit: rerun the features3d step")
    k = {"features": features.meta.get("unit"), "spacing": h, "absolute": 1.0}[options.units]
    k = float(k)
    alpha, beta = options.alpha * k, options.beta * k
    kp = features.points3D.astype(np.float64)

    zeta_kp, pos_kp, pos_obs = _positives(kp, tracks, alpha)
    n_neg = int(round(options.negative_ratio * pos_kp.size))
    neg_kp, neg_obs = _negatives(kp, tracks, beta, n_neg, np.random.default_rng(options.seed))

    kp_index = np.concatenate([pos_kp, neg_kp]).astype(np.int64)
    obs = np.concatenate([pos_obs, neg_obs]).astype(np.int64)
    label = np.concatenate([np.ones(pos_kp.size, np.uint8), np.zeros(neg_kp.size, np.uint8)])
    image = tracks.obs_image[obs]
    point2d = tracks.obs_idx[obs]
    feats = read_database_features(Path(database), tracks.image_names)
    desc2d = np.zeros((obs.size, 128), dtype=np.uint8)
    xy = np.zeros((obs.size, 2), dtype=np.float32)
    for i, name in enumerate(tracks.image_names):
        sel = np.flatnonzero(image == i)
        f = feats[name]
        desc2d[sel] = f.descriptors[point2d[sel]]
        xy[sel] = f.points2D[point2d[sel]]
    sparse_xyz = tracks.points3D[tracks.obs_point[obs]]
    distance = np.linalg.norm(kp[kp_index] - sparse_xyz, axis=1)
    n_pos = pos_kp.size
    positions, triangulated, tri_report = triangulate_keypoints(
        rec,
        Observations(pos_kp, image[:n_pos], xy[:n_pos].astype(np.float64),
                     tracks.obs_point[pos_obs], tracks.points3D, tracks.image_names),
        kp,
        options.triangulation(),
    )  # fmt: skip

    # diagnostics: where a positive's 3D keypoint lands in its image (model poses)
    uv = _reprojection(rec, tracks.image_names, image[: pos_kp.size], kp[pos_kp])
    err = np.linalg.norm(uv - xy[: pos_kp.size], axis=1)
    err = np.where(np.isfinite(err), err, np.inf)
    arrays = {
        "kp_index": kp_index,
        "label": label,
        "desc2d": desc2d,
        "points2D": xy,
        "image_index": image.astype(np.int32),
        "point2D_idx": point2d.astype(np.int64),
        "point3D_id": tracks.point_ids[tracks.obs_point[obs]],
        "distance": distance.astype(np.float32),
        "point3D_xyz": sparse_xyz,  # float64: the pair's sparse point (the dataset's frame)
        "keypoint_xyz": positions,  # float64 (K, 3): triangulated where well constrained
        "keypoint_triangulated": triangulated,
        "image_names": np.array(tracks.image_names),
    }
    pct = {f"p{q}": float(np.percentile(err, q)) for q in (25, 50, 75, 90, 95)} if err.size else {}
    report = {
        "keypoints_3d": len(features),
        "keypoints_with_pairs": int(np.unique(pos_kp).size),
        "keypoints_with_pairs_fraction": float(np.unique(pos_kp).size / max(len(features), 1)),
        "zeta_pairs": int(zeta_kp.size),
        "positives": int(pos_kp.size),
        "negatives": int(neg_kp.size),
        "sparse_points": int(tracks.points3D.shape[0]),
        "train_images": len(tracks.image_names),
        "spacing": h,
        "unit": k,
        "alpha": alpha,
        "beta": beta,
        "options": asdict(options),
        "triangulation": tri_report,
        "positive_reprojection_px": {
            **pct,
            "within_6px": float(np.mean(err <= 6.0)) if err.size else None,
            "poses": "sparse model (ground-truth frame where the dataset has one)",
        },
    }
    logger.info(
        "pairs: %d/%d keypoints paired (%d triangulated), %d positives, %d negatives "
        "(alpha %.4g, beta %.4g)",
        report["keypoints_with_pairs"],
        len(features),
        tri_report["triangulated"],
        report["positives"],
        report["negatives"],
        alpha,
        beta,
    )
    return arrays, report


def write_pairs(npz: Path, report_json: Path, arrays: dict[str, np.ndarray], report: dict) -> None:
    """``pairs.npz`` then ``pairs.json``, each atomically."""
    write_npz(npz, **arrays)
    write_json(report_json, report)


def pairs_options(params: Mapping[str, Any], *, seed: int) -> PairsOptions:
    """PairsOptions from a dataset's validated ``params`` (section train_pairs)."""
    return PairsOptions(**params["train_pairs"], seed=seed)


def read_pairs_report(path: Path) -> dict[str, Any]:
    """``pairs.json``; its ``alpha`` and ``beta`` (map units) must be there and finite."""
    report = read_json(path, "training-pair report")
    for key in ("alpha", "beta"):
        value = report.get(key)
        if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
            raise InputError(f"{path}: {key} must be a positive number, got {value!r}")
    return report


def read_pairs(path: Path) -> dict[str, np.ndarray]:
    """The arrays of ``pairs.npz``."""
    path = Path(path)
    if not path.is_file():
        raise MissingInputError(f"No training pairs at {path}")
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


__all__ = [
    "PairsOptions",
    "SparseTracks",
    "build_training_pairs",
    "pairs_options",
    "read_pairs",
    "read_pairs_report",
    "train_tracks",
    "write_pairs",
]
