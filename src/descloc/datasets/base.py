"""The normalised dataset layout every format is converted into.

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
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import pandas as pd

from descloc.errors import InputError, MissingInputError
from descloc.utils.frame import choose_offset, pose_to_local
from descloc.utils.geometry import Pose
from descloc.utils.io import read_json, write_csv, write_json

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


def _place(src: Path, dst: Path, link: bool) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    if link:
        os.symlink(os.path.abspath(src), dst)
    else:
        shutil.copy2(src, dst)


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
EMPTY_PLY = (
    "ply\nformat ascii 1.0\nelement vertex 0\n"
    "property float x\nproperty float y\nproperty float z\nend_header\n"
)


def _check_records(name: str, images: Sequence[ImageRecord], scanner: Path | None) -> None:
    """Everything :func:`write_normalized` refuses, checked before anything is written."""
    if not images:
        raise InputError(f"Dataset {name!r}: no images found")
    names = [r.name for r in images]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})[:5]
        raise InputError(f"Dataset {name!r}: duplicate image names {dup}")
    for r in images:
        if r.split not in SPLITS:
            raise InputError(f"Dataset {name!r}: image {r.name!r} has no train/query split")
        if not r.source.is_file():
            raise MissingInputError(f"Dataset {name!r}: no image at {r.source}")
        pose = r.cam_from_world
        if pose is not None and not (np.isfinite(pose.R).all() and np.isfinite(pose.t).all()):
            raise InputError(f"Dataset {name!r}: image {r.name!r} has a non-finite pose")
    if any(r.cam_from_world is not None for r in images):
        bare = [r.name for r in records_in(images, "query") if r.cam_from_world is None]
        if bare:
            raise InputError(
                f"Dataset {name!r}: {len(bare)} query image(s) have no ground-truth pose "
                f"(e.g. {bare[0]!r}; all: {bare[:10]}), so they cannot be evaluated: choose "
                "queries among the images with ground truth (split.method list, or another "
                "split.offset / split.step)"
            )
    if scanner is not None and not scanner.is_file():
        raise MissingInputError(f"Dataset {name!r}: no scanner point cloud at {scanner}")


def _replace_dir(staging: Path, out: Path) -> None:
    """Put the finished ``staging`` folder at ``out``, replacing whatever was there."""
    old = out.with_name(f".{out.name}.old")
    if old.exists():  # a run killed while replacing: the folder it replaced
        shutil.rmtree(old)
    if not out.exists() and not out.is_symlink():
        staging.rename(out)
        return
    out.rename(old)
    staging.rename(out)
    shutil.rmtree(old)


def write_normalized(
    out_dir: str | os.PathLike[str],
    *,
    name: str,
    fmt: str,
    records: DatasetRecords,
    link: bool = True,
) -> Path:
    """Write the normalised layout for ``records`` (every image must have a split).

    The function owns ``out_dir``: the layout is written into a staging folder beside it that
    then replaces ``out_dir`` whole, so no file of an earlier ingestion survives and a killed
    run leaves the old folder (or none) in place. ``split.csv``, ``cameras.csv``,
    ``gt_poses.csv``, ``scanner.ply``, ``images/`` and ``dataset.json`` are always written
    (the tables with their header only, ``scanner.ply`` with no points, where the dataset has
    none): ``dataset.json``'s ``files`` says which hold data, and later stages decide from it.
    """
    out = Path(out_dir)
    images: Sequence[ImageRecord] = records.images
    _check_records(name, images, records.scanner)
    names = [r.name for r in images]

    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.with_name(f".{out.name}.partial")
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir()
    (staging / "images").mkdir()
    for r in images:
        _place(r.source, staging / "images" / r.name, link)
        if r.depth is not None:
            _place(r.depth, staging / "depth" / (r.name + ".png"), link)

    write_csv(
        staging / LAYOUT["split"],
        pd.DataFrame({"image": names, "split": [r.split for r in images]}),
    )
    cams = [r for r in images if r.camera is not None]
    rows = [
        {
            "image": r.name,
            "model": r.camera.model,
            "width": r.camera.width,
            "height": r.camera.height,
            "params": " ".join(f"{p:.10g}" for p in r.camera.params),
        }
        for r in cams
        if r.camera is not None
    ]
    write_csv(staging / LAYOUT["cameras"], pd.DataFrame(rows, columns=CAMERA_COLUMNS))
    posed = [r for r in images if r.cam_from_world is not None]

    from descloc.datasets.scan import read_scan
    from descloc.pointcloud.formats import PointCloud, write_ply

    # the local frame (descloc.utils.frame): the scan's rounded centre where its coordinates
    # are too large for float32, else the ground truth's camera centres'; 0 where small
    scan = read_scan(records.scanner, units=records.scan_units) if records.scanner else None
    anchor = scan.points() if scan else [r.cam_from_world.center for r in posed]
    offset = choose_offset(anchor)
    if offset.any():
        logger.info("dataset %s: local frame offset %s (frame_offset in dataset.json)", name,
                    " ".join(f"{v:.10g}" for v in offset))  # fmt: skip
    rows = [
        {"image": r.name, **pose_to_local(r.cam_from_world, offset).as_row()}
        for r in posed
        if r.cam_from_world
    ]
    write_csv(staging / LAYOUT["gt_poses"], pd.DataFrame(rows, columns=POSE_COLUMNS))
    if scan is None:  # a valid PLY without points: dataset.json says "no scanner"
        (staging / LAYOUT["scanner"]).write_text(EMPTY_PLY)
    else:  # any format -> PLY, in the local frame (float32 is exact enough there)
        local = PointCloud(scan.local(offset), scan.cloud.colors)  # a LAS offset: exact
        write_ply(staging / LAYOUT["scanner"], local)

    n_train = len(records_in(images, "train"))
    meta: dict[str, Any] = {
        "name": name,
        "format": fmt,
        "units": records.units,
        "counts": {
            "images": len(images),
            "train": n_train,
            "query": len(images) - n_train,
            "with_ground_truth": len(posed),
            "with_intrinsics": len(cams),
            "with_depth": sum(r.depth is not None for r in images),
        },
        "files": {
            "cameras": bool(cams),
            "gt_poses": bool(posed),
            "scanner": records.scanner is not None,
        },
        "frame_offset": [float(v) for v in offset],
    }
    if scan is not None:
        meta["scan"] = {"file": records.scanner.name, "points": len(scan.cloud),
                        "dropped_not_finite": scan.dropped, "units": scan.units,
                        "metres_per_unit": scan.scale}  # fmt: skip
    if records.depth_scale is not None:
        meta["depth_scale_m"] = records.depth_scale
    meta.update(records.extra)
    write_json(staging / LAYOUT["meta"], meta)
    _replace_dir(staging, out)
    logger.info("dataset %s: %d images (%d train) -> %s", name, len(images), n_train, out)
    return out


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
