"""The localization results files: ``poses.csv`` (one row per query, failures recorded, never
dropped), its chunks with timings and reasons, and the inlier matches of each registered query.

Poses are world-to-camera (``x_cam = R x_world + t``, docs/conventions.md), quaternion w first.
The chunks are in the local frame of the map (:mod:`descloc.utils.frame`); ``poses.csv`` and
``details.csv``, which leave the project, are in the user's frame (the local frame plus the
dataset's ``frame_offset``, in float64, 15 significant digits) and add the camera centre
``cx, cy, cz``: a step that reads them back for the map's frame uses :func:`read_local_poses`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from descloc.data import images_in, read_split
from descloc.errors import InputError, MissingInputError
from descloc.sfm.sift import Features2D
from descloc.utils.geometry import quat_from_rotmat
from descloc.utils.io import write_csv, write_npz

POSE_COLUMNS = ["image", "registered", "qw", "qx", "qy", "qz", "tx", "ty", "tz", "inliers",
                "matches", "seconds"]  # fmt: skip
CENTRE_COLUMNS = ["cx", "cy", "cz"]  # the camera centre, in poses.csv (the user's frame)
# poses.csv's columns: a chunk's, with the camera centre after the translation
OUTPUT_COLUMNS = [*POSE_COLUMNS[:9], *CENTRE_COLUMNS, *POSE_COLUMNS[9:]]
# what a refiner reads of the chunk it refines: the poses and the time they took
LOCATED_COLUMNS = [*POSE_COLUMNS[:9], "seconds"]
USER_FLOAT_FORMAT = "%.15g"  # coordinates of the user's frame (10^7 m to 1e-8 m)


def is_registered(value: Any) -> bool:
    """A poses.csv ``registered`` cell (bool, or its text after a CSV round trip)."""
    return str(value).strip().lower() in ("true", "1")


@dataclass
class QueryResult:
    """One query's outcome (a row of poses.csv plus diagnostics)."""

    image: str
    registered: bool
    R: np.ndarray | None = None
    t: np.ndarray | None = None
    inliers: int = 0
    matches: int = 0
    seconds: float = 0.0
    timing: dict[str, float] = field(default_factory=dict)  # step -> seconds, nothing else
    # Descriptor-Matcher: the shortlist's candidate pairs its forest scored (with the cascade,
    # by its first trees; a count, not a time); None for a method that scores no pairs
    pairs_scored: int | None = None
    reason: str = ""
    inlier_points2D: np.ndarray | None = None  # (I, 2) COLMAP pixels (as extracted)
    inlier_points3D: np.ndarray | None = None  # (I, 3) the 3D keypoints they matched
    features: Features2D | None = None  # the photo's SIFT the localizer extracted

    @classmethod
    def of_pose(
        cls, image: str, pose: Any, *, matches: int, timing: dict[str, float], **extra: Any
    ) -> QueryResult:
        """From an estimator's result (its ``registered``, ``cam_from_world_R``,
        ``cam_from_world_t``, ``num_inliers`` and ``reason``)."""
        return cls(
            image=image,
            registered=pose.registered,
            R=pose.cam_from_world_R,
            t=pose.cam_from_world_t,
            inliers=pose.num_inliers,
            matches=matches,
            timing=timing,
            reason=pose.reason,
            **extra,
        )

    def row(self) -> dict[str, Any]:
        q = quat_from_rotmat(self.R) if self.registered else [np.nan] * 4
        t = self.t if self.registered else [np.nan] * 3
        return {
            "image": self.image,
            "registered": bool(self.registered),
            "qw": q[0],
            "qx": q[1],
            "qy": q[2],
            "qz": q[3],
            "tx": t[0],
            "ty": t[1],
            "tz": t[2],
            "inliers": int(self.inliers),
            "matches": int(self.matches),
            "seconds": float(self.seconds),
        }

    def diagnostics(self) -> dict[str, Any]:
        """What details.csv adds to :meth:`row`: ``seconds_<step>`` per timed step, then
        ``pairs_scored`` (a count, where the method scores candidate pairs) and ``reason``."""
        out: dict[str, Any] = {f"seconds_{k}": v for k, v in self.timing.items()}
        if self.pairs_scored is not None:
            out["pairs_scored"] = int(self.pairs_scored)
        out["reason"] = self.reason
        return out


def write_results(path: Path, results: list[QueryResult]) -> Path:
    """poses.csv rows plus diagnostics (timing split, pairs scored, reason:
    :meth:`QueryResult.diagnostics`) in the same table; a chunk
    without queries is a valid table with the poses.csv columns and no rows."""
    rows = [{**r.row(), **r.diagnostics()} for r in results]
    frame = pd.DataFrame(rows) if rows else pd.DataFrame(columns=[*POSE_COLUMNS, "reason"])
    return write_csv(Path(path), frame)


def read_poses(path: Path, *, columns: list[str] = POSE_COLUMNS[:9]) -> pd.DataFrame:
    """A poses.csv (or a chunk of one) with at least ``columns`` (default: image, registered
    and the pose)."""
    path = Path(path)
    if not path.is_file():
        raise MissingInputError(f"No poses at {path}")
    df = pd.read_csv(path, dtype={"image": str})
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing columns {missing} (expected {columns})")
    return df


def _write_per_query(path: Path, per_query: dict[str, dict[str, np.ndarray]]) -> Path:
    """Arrays ``names`` and, for the k-th name's arrays, ``{key}_k``: the layout of the
    per-query files (inliers, features)."""
    arrays = {f"{key}_{k}": a for k, got in enumerate(per_query.values()) for key, a in got.items()}
    return write_npz(Path(path), names=np.array(list(per_query), dtype=str), **arrays)


def _read_per_query(path: Path, keys: tuple[str, ...]) -> dict[str, tuple[np.ndarray, ...]]:
    """name -> its arrays ``keys``, from a file :func:`_write_per_query` wrote."""
    with np.load(path, allow_pickle=False) as z:
        return {
            name: tuple(z[f"{key}_{k}"] for key in keys)
            for k, name in enumerate(z["names"].tolist())
        }


def write_inliers(path: Path, results: list[QueryResult]) -> Path:
    """The registered queries' inlier 2D-3D matches (for the localization figure): arrays
    ``names`` and, per query k, ``points2D_k`` (I, 2) and ``points3D_k`` (I, 3)."""
    return _write_per_query(path, {
        r.image: {"points2D": np.asarray(r.inlier_points2D, dtype=np.float32),
                  "points3D": np.asarray(r.inlier_points3D, dtype=np.float64)}
        for r in results if r.registered and r.inlier_points2D is not None
    })  # fmt: skip


def read_inliers(paths: list[Path]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """image -> (points2D, points3D) from the files :func:`write_inliers` wrote."""
    out: dict[str, tuple[np.ndarray, ...]] = {}  # two arrays a name
    for p in paths:
        out.update(_read_per_query(p, ("points2D", "points3D")))
    return out


def write_features(path: Path, results: list[QueryResult]) -> Path:
    """The photo's SIFT of every query that has it (what a refiner reuses): arrays ``names``
    and, per query k, ``points2D_k`` (N, 2) float32, ``scales_k`` (N,) float32 and
    ``descriptors_k`` (N, 128) uint8."""
    return _write_per_query(path, {
        r.image: {"points2D": np.asarray(r.features.points2D, dtype=np.float32),
                  "scales": np.asarray(r.features.scales, dtype=np.float32),
                  "descriptors": np.asarray(r.features.descriptors, dtype=np.uint8)}
        for r in results if r.features is not None
    })  # fmt: skip


def read_features(path: Path) -> dict[str, Features2D]:
    """image -> its SIFT, from the file :func:`write_features` wrote."""
    path = Path(path)
    if not path.is_file():
        raise MissingInputError(f"No query features at {path}")
    keys = ("points2D", "scales", "descriptors")
    return {name: Features2D(*arrays) for name, arrays in _read_per_query(path, keys).items()}


def chunk_queries(split: Path, chunk: int, chunks: int) -> list[str]:
    """Queries of chunk ``chunk`` of ``chunks`` (every chunks-th query, in split order; a
    chunk beyond the number of queries has none)."""
    if not 0 <= chunk < chunks:
        raise ValueError(f"chunk {chunk} is outside 0..{chunks - 1}")
    return images_in(read_split(Path(split)), "query")[chunk::chunks]


def _rotations(df: pd.DataFrame) -> np.ndarray:
    """(N, 3, 3) world-to-camera rotations of a poses table's rows (all registered)."""
    q = df[["qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64)
    return Rotation.from_quat(q, scalar_first=True).as_matrix()


def _registered(df: pd.DataFrame) -> np.ndarray:
    return df["registered"].map(is_registered).to_numpy(dtype=bool)


def to_user_frame(df: pd.DataFrame, frame_offset: Any) -> pd.DataFrame:
    """A poses table of the local frame in the user's frame: ``t - R o`` and the camera
    centre ``c + o`` (columns cx, cy, cz after tz; NaN where unregistered), in float64."""
    o = np.broadcast_to(np.asarray(frame_offset, dtype=np.float64), (3,))
    out = df.copy()
    for c in ("tx", "ty", "tz", *CENTRE_COLUMNS):
        out[c] = np.nan
    reg = _registered(df)
    if reg.any():
        rows = df[reg]
        R = _rotations(rows)
        t = rows[["tx", "ty", "tz"]].to_numpy(dtype=np.float64)
        centre = -np.einsum("nji,nj->ni", R, t) + o  # -R^T t, then the offset (exact enough)
        out.loc[reg, ["tx", "ty", "tz"]] = t - R @ o
        out.loc[reg, CENTRE_COLUMNS] = centre
    at = out.columns.get_loc("tz") + 1
    rest = [c for c in out.columns if c not in CENTRE_COLUMNS]
    return out[rest[:at] + CENTRE_COLUMNS + rest[at:]]


def read_local_poses(
    path: Path, frame_offset: Any, *, columns: list[str] = POSE_COLUMNS[:9]
) -> pd.DataFrame:
    """A ``poses.csv`` (the user's frame) with its translations in the local frame (``t + R
    o``), for steps that set its poses against the map or the dataset's ground truth."""
    df = read_poses(Path(path), columns=columns)
    o = np.broadcast_to(np.asarray(frame_offset, dtype=np.float64), (3,))
    reg = _registered(df)
    if reg.any() and o.any():
        rows = df[reg]
        t = rows[["tx", "ty", "tz"]].to_numpy(dtype=np.float64)
        df.loc[reg, ["tx", "ty", "tz"]] = t + _rotations(rows) @ o
    return df


def merge_chunks(
    chunk_files: list[Path], out: Path, details_out: Path, *, frame_offset: Any
) -> pd.DataFrame:
    """``poses.csv`` (:data:`OUTPUT_COLUMNS`) and ``details.csv`` (with timings and
    reasons), in the user's frame (:func:`to_user_frame` with the dataset's ``frame_offset``);
    chunks without queries add no rows."""
    frames = [read_poses(Path(p), columns=POSE_COLUMNS) for p in chunk_files]
    frames = [f for f in frames if len(f)] or frames[:1]
    df = pd.concat(frames, ignore_index=True).sort_values("image", kind="stable")
    df = to_user_frame(df, frame_offset)
    write_csv(Path(details_out), df, float_format=USER_FLOAT_FORMAT)
    write_csv(Path(out), df[OUTPUT_COLUMNS], float_format=USER_FLOAT_FORMAT)
    return df
