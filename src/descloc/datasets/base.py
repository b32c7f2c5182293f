"""The normalised dataset layout every format is converted into.

``results/{dataset}/dataset/`` holds:

- ``images/``: one symbolic link (or copy) per image, under the image's name;
- ``split.csv``: ``image,split`` with split in {train, query};
- ``cameras.csv``: ``image,model,width,height,params`` where the format gives intrinsics
  (COLMAP camera model name and its parameters, space separated, in COLMAP's pixel
  convention: the centre of the top-left pixel is (0.5, 0.5));
- ``gt_poses.csv``: ``image,qw,qx,qy,qz,tx,ty,tz`` where the format has ground truth
  (world-to-camera, unit quaternion w first, translation in the dataset's units);
- ``depth/``: per-image depth maps where the format has them (16-bit PNG, see dataset.json);
- ``scanner.ply``: a point cloud in the ground-truth frame, where the dataset gives one;
- ``dataset.json``: name, format, units, counts (written last).
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pandas as pd

from descloc.geometry import Pose
from descloc.io import write_csv, write_json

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
            raise ValueError(f"Unknown camera model: {self.model}")
        if len(self.params) != CAMERA_MODELS[self.model]:
            raise ValueError(
                f"Camera model {self.model} takes {CAMERA_MODELS[self.model]} parameters, "
                f"got {len(self.params)}"
            )
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"Invalid image size {self.width}x{self.height}")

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


def write_normalized(
    out_dir: str | os.PathLike[str],
    *,
    name: str,
    fmt: str,
    records: DatasetRecords,
    link: bool = True,
) -> Path:
    """Write the normalised layout for ``records`` (every image must have a split)."""
    out = Path(out_dir)
    images: Sequence[ImageRecord] = records.images
    if not images:
        raise ValueError(f"Dataset {name!r}: no images found")
    names = [r.name for r in images]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})[:5]
        raise ValueError(f"Dataset {name!r}: duplicate image names {dup}")
    for r in images:
        if r.split not in SPLITS:
            raise ValueError(f"Dataset {name!r}: image {r.name!r} has no train/query split")
        if not r.source.is_file():
            raise FileNotFoundError(f"Dataset {name!r}: no image at {r.source}")

    out.mkdir(parents=True, exist_ok=True)
    for sub in ("images", "depth"):  # this function owns these: no stale files from an old run
        if (out / sub).exists():
            shutil.rmtree(out / sub)
    for r in images:
        _place(r.source, out / "images" / r.name, link)
        if r.depth is not None:
            _place(r.depth, out / "depth" / (r.name + ".png"), link)

    write_csv(out / "split.csv", pd.DataFrame({"image": names, "split": [r.split for r in images]}))

    cams = [r for r in images if r.camera is not None]
    if cams:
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
        write_csv(out / "cameras.csv", pd.DataFrame(rows))

    posed = [r for r in images if r.cam_from_world is not None]
    if posed:
        rows = []
        for r in posed:
            assert r.cam_from_world is not None  # narrowed above
            rows.append({"image": r.name, **r.cam_from_world.as_row()})
        write_csv(out / "gt_poses.csv", pd.DataFrame(rows))

    if records.scanner is not None:
        if not records.scanner.is_file():
            raise FileNotFoundError(
                f"Dataset {name!r}: no scanner point cloud at {records.scanner}"
            )
        if records.scanner.suffix.lower() == ".ply":
            _place(records.scanner, out / "scanner.ply", link=False)
        else:  # PCD / LAS / LAZ / E57 -> PLY
            from descloc.pointcloud import read_point_cloud, write_ply

            write_ply(out / "scanner.ply", read_point_cloud(records.scanner))

    n_train = sum(r.split == "train" for r in images)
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
    }
    if records.depth_scale is not None:
        meta["depth_scale_m"] = records.depth_scale
    meta.update(records.extra)
    write_json(out / "dataset.json", meta)
    logger.info("dataset %s: %d images (%d train) -> %s", name, len(images), n_train, out)
    return out


def read_split(dataset_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """Read ``split.csv`` of a normalised dataset."""
    path = Path(dataset_dir) / "split.csv"
    if not path.is_file():
        raise FileNotFoundError(f"No split file at {path}")
    return pd.read_csv(path, dtype={"image": str, "split": str})


def read_gt_poses(dataset_dir: str | os.PathLike[str]) -> dict[str, Pose]:
    """Read ``gt_poses.csv`` of a normalised dataset into ``{image: Pose}``."""
    path = Path(dataset_dir) / "gt_poses.csv"
    if not path.is_file():
        raise FileNotFoundError(f"No ground-truth poses at {path}")
    df = pd.read_csv(path, dtype={"image": str})
    return {
        row.image: Pose.from_quat_t([row.qw, row.qx, row.qy, row.qz], [row.tx, row.ty, row.tz])
        for row in df.itertuples(index=False)
    }


def read_cameras(dataset_dir: str | os.PathLike[str]) -> dict[str, Camera]:
    """Read ``cameras.csv`` of a normalised dataset into ``{image: Camera}``."""
    path = Path(dataset_dir) / "cameras.csv"
    if not path.is_file():
        raise FileNotFoundError(f"No cameras file at {path}")
    df = pd.read_csv(path, dtype={"image": str, "model": str, "params": str})
    return {
        row.image: Camera(
            model=row.model,
            width=int(row.width),
            height=int(row.height),
            params=tuple(float(p) for p in str(row.params).split()),
        )
        for row in df.itertuples(index=False)
    }
