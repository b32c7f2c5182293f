"""The data model, the ground floor every layer may import: cameras, poses, the records a
format gives, and the normalised dataset layout every format is converted into, with its
readers (its writer is ingestion's: :func:`descloc.datasets.normalized.write_normalized`).

``results/{dataset}/dataset/`` holds:

- ``images/``: one symbolic link (or copy) per image, under the image's name;
- ``split.csv``: ``image,split`` with split in {train, query};
- ``cameras.csv``: ``image,model,width,height,params``, a row per image the format gives
  intrinsics for (COLMAP camera model name and its parameters, space separated, in COLMAP's
  pixel convention: the centre of the top-left pixel is (0.5, 0.5));
- ``gt_poses.csv``: ``image,qw,qx,qy,qz,tx,ty,tz``, a row per image with ground truth
  (world-to-camera, unit quaternion w first, translation in the dataset's units);
- ``depth/``: per-image depth maps where the format has them (16-bit PNG, see dataset.json);
- ``scanner.ply``: a point cloud in the ground-truth frame (no points where the dataset gives
  none), read and checked at ingestion (:mod:`descloc.datasets.scan`);
- ``dataset.json``: name, format, units, counts, ``files``: whether the dataset has
  intrinsics (``cameras``), ground truth (``gt_poses``) and a scanner cloud (``scanner``), and
  ``frame_offset``.

Poses and the scan are in the **local frame**: the user's coordinates less ``frame_offset``
(:mod:`descloc.utils.frame`; 0 unless the scan, or without one the ground-truth cameras, lie
more than 1 km from the origin, as survey coordinates do). What leaves the project adds it
back.

Every file is always written (tables with their header only where empty), so that each is a
declared output of ingestion and a declared input of the stages that read it; those stages
decide from ``dataset.json`` (:func:`has_file`), never from which files exist. Numbers are
finite: readers refuse anything else naming the file, line and image.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import pandas as pd

from descloc.errors import InputError, MissingInputError
from descloc.utils.geometry import Pose
from descloc.utils.io import read_json

if TYPE_CHECKING:
    import pycolmap

logger = logging.getLogger(__name__)

Split = Literal["train", "query"]
SPLITS: tuple[Split, ...] = ("train", "query")

# Number of parameters of the COLMAP camera models this project writes.
CAMERA_MODELS: dict[str, int] = {
    "SIMPLE_PINHOLE": 3,  # f, cx, cy
    "PINHOLE": 4,  # fx, fy, cx, cy
    "SIMPLE_RADIAL": 4,  # f, cx, cy, k
    "RADIAL": 5,  # f, cx, cy, k1, k2
    "OPENCV": 8,  # fx, fy, cx, cy, k1, k2, p1, p2
}


@dataclass(frozen=True, kw_only=True)
class Camera:
    """Intrinsics of one image as a COLMAP camera model."""

    model: str
    width: int
    height: int
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.model not in CAMERA_MODELS:
            raise InputError(f"Unknown camera model: {self.model}")
        if len(self.params) != CAMERA_MODELS[self.model]:
            raise InputError(
                f"Camera model {self.model} takes {CAMERA_MODELS[self.model]} parameters, "
                f"got {len(self.params)}"
            )
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"Invalid image size {self.width}x{self.height}")
        if not all(math.isfinite(p) for p in self.params):
            raise InputError(f"Camera {self.model} has non-finite parameters {self.params}")

    def to_pycolmap(self) -> pycolmap.Camera:
        """This camera as a ``pycolmap.Camera``."""
        import pycolmap

        return pycolmap.Camera(
            model=self.model,
            width=int(self.width),
            height=int(self.height),
            params=np.asarray(self.params, dtype=np.float64),
        )

    @staticmethod
    def pinhole(K: Any, width: int, height: int, pixel_offset: float = 0.0) -> Camera:
        """PINHOLE camera from a 3x3 K; ``pixel_offset`` is added to the principal point
        (0.5 converts a K whose integer coordinates are pixel centres to COLMAP's)."""
        return Camera(
            model="PINHOLE",
            width=int(width),
            height=int(height),
            params=(
                float(K[0][0]),
                float(K[1][1]),
                float(K[0][2]) + pixel_offset,
                float(K[1][2]) + pixel_offset,
            ),
        )


@dataclass(kw_only=True)
class ImageRecord:
    """One image of a dataset, as a format reader finds it."""

    name: str  # relative name inside images/ (may contain '/')
    source: Path  # the image file as it exists on disk
    split: Split | None = None  # official split where the format defines one
    cam_from_world: Pose | None = None  # ground truth, where the format has it
    camera: Camera | None = None  # intrinsics, where the format gives them
    depth: Path | None = None  # depth map file, where the format has one


@dataclass(kw_only=True)
class DatasetRecords:
    """What a format reader returns: images plus dataset-level facts."""

    images: list[ImageRecord]
    units: str  # "m" or "model units"
    scanner: Path | None = None  # a point cloud in the ground-truth frame, if any
    scan_units: str | None = None  # what the scanner cloud is in (None: metres), scan_units
    depth_scale: float | None = None  # metres per depth-map unit
    extra: dict[str, Any] = field(default_factory=dict)  # anything else for dataset.json


# the files of the layout, by the names the steps give them (rule ingest's outputs)
LAYOUT: dict[str, str] = {
    "split": "split.csv",
    "cameras": "cameras.csv",
    "gt_poses": "gt_poses.csv",
    "scanner": "scanner.ply",
    "images": "images",
    "meta": "dataset.json",
}
CAMERA_COLUMNS = ["image", "model", "width", "height", "params"]
POSE_COLUMNS = ["image", "qw", "qx", "qy", "qz", "tx", "ty", "tz"]


def read_meta(path: str | os.PathLike[str]) -> dict[str, Any]:
    """``dataset.json`` of a normalised dataset."""
    meta = read_json(path, "dataset description")
    if not isinstance(meta.get("files"), dict):
        raise InputError(f"{path}: no 'files' entry (ingested by an older version: re-ingest)")
    return meta


def units_of(meta: Mapping[str, Any]) -> str:
    """The dataset's position unit per its ``dataset.json``: "m", or "model units" (COLMAP's
    arbitrary scale, also where an older file does not say)."""
    return str(meta.get("units", "model units"))


def has_file(meta: Mapping[str, Any], kind: str) -> bool:
    """Whether the dataset holds ``kind`` ('cameras', 'gt_poses' or 'scanner') per its
    ``dataset.json``: the one place later stages decide this from."""
    return bool(meta["files"][kind])


def _read_table(path: Path, what: str, columns: list[str], dtype: dict[str, Any]) -> pd.DataFrame:
    if not path.is_file():
        raise MissingInputError(f"No {what} at {path}")
    try:
        df = pd.read_csv(path, dtype=dtype)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as e:
        raise InputError(f"{path}: cannot read the {what} ({e})") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing columns {missing} (expected {columns})")
    return df


def _finite_rows(path: Path, df: pd.DataFrame, columns: list[str]) -> None:
    """Refuse a table with a missing or non-finite number, naming file, line and image."""
    values = df[columns].to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{path}:{i + 2}: image {df.image.iloc[i]!r} has a missing or non-finite value "
            f"in {columns}"
        )


def read_split(path: str | os.PathLike[str]) -> pd.DataFrame:
    """``split.csv`` of a normalised dataset: columns image, split."""
    path = Path(path)
    df = _read_table(path, "split file", ["image", "split"], {"image": str, "split": str})
    bad = df[~df.split.isin(SPLITS)]
    if len(bad):
        raise InputError(
            f"{path}:{int(bad.index[0]) + 2}: image {bad.image.iloc[0]!r} has split "
            f"{bad.split.iloc[0]!r} (expected train or query)"
        )
    return df


def records_in(images: Sequence[ImageRecord], split: Split) -> list[ImageRecord]:
    """The records of ``split`` ("train" or "query") among ``images``, in order."""
    if split not in SPLITS:
        raise ValueError(f"Unknown split: {split!r} (one of {SPLITS})")
    return [r for r in images if r.split == split]


def split_summary(images: Sequence[ImageRecord], what: str = "images") -> str:
    """ "N images (a train, b query)", for the log."""
    n_train, n_query = (len(records_in(images, s)) for s in SPLITS)
    return f"{len(images)} {what} ({n_train} train, {n_query} query)"


def images_in(table: pd.DataFrame, split: Split) -> list[str]:
    """The images of ``split`` ("train" or "query") in a :func:`read_split` table, in order."""
    if split not in SPLITS:
        raise ValueError(f"Unknown split: {split!r} (one of {SPLITS})")
    return table.loc[table.split == split, "image"].tolist()


def _unique_images(path: Path, df: pd.DataFrame) -> None:
    """Refuse a table that gives an image twice, naming the image and both lines (a dict of
    its rows would silently keep the last one)."""
    first: dict[str, int] = {}
    for i, image in enumerate(df.image):
        j = first.setdefault(image, i)
        if j != i:
            raise InputError(
                f"{path}: image {image!r} is on lines {j + 2} and {i + 2}; give each image one row"
            )


def read_gt_poses(path: str | os.PathLike[str]) -> dict[str, Pose]:
    """``gt_poses.csv`` of a normalised dataset as ``{image: Pose}``; non-finite values and
    an image on two rows are refused naming the file, line(s) and image."""
    path = Path(path)
    df = _read_table(path, "ground-truth poses", POSE_COLUMNS, {"image": str})
    _unique_images(path, df)
    _finite_rows(path, df, POSE_COLUMNS[1:])
    out = {}
    for i, row in enumerate(df.itertuples(index=False)):
        try:
            pose = Pose.from_quat_t([row.qw, row.qx, row.qy, row.qz], [row.tx, row.ty, row.tz])
        except ValueError as e:
            raise InputError(f"{path}:{i + 2}: image {row.image!r}: {e}") from None
        out[row.image] = pose
    return out


def read_cameras(path: str | os.PathLike[str]) -> dict[str, Camera]:
    """``cameras.csv`` of a normalised dataset as ``{image: Camera}``; bad or non-finite
    values and an image on two rows are refused naming the file, line(s) and image."""
    path = Path(path)
    df = _read_table(
        path, "cameras file", CAMERA_COLUMNS, {"image": str, "model": str, "params": str}
    )
    _unique_images(path, df)
    out = {}
    for i, row in enumerate(df.itertuples(index=False)):
        try:
            out[row.image] = Camera(
                model=row.model,
                width=int(row.width),
                height=int(row.height),
                params=tuple(float(p) for p in str(row.params).split()),
            )
        except ValueError as e:
            raise InputError(f"{path}:{i + 2}: image {row.image!r}: {e}") from None
    return out
