"""The writer of the normalised layout (:mod:`descloc.data`): a format's records into
``results/{dataset}/dataset/``, the scan read and checked (:mod:`descloc.datasets.scan`), the
local frame chosen, everything written atomically."""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from descloc.data import (
    CAMERA_COLUMNS,
    LAYOUT,
    POSE_COLUMNS,
    SPLITS,
    DatasetRecords,
    ImageRecord,
    records_in,
)
from descloc.errors import InputError, MissingInputError
from descloc.utils.frame import choose_offset, pose_to_local
from descloc.utils.io import write_csv, write_json

logger = logging.getLogger(__name__)


def _place(src: Path, dst: Path, link: bool) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    if link:
        os.symlink(os.path.abspath(src), dst)
    else:
        shutil.copy2(src, dst)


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
        pd.DataFrame({"image": [r.name for r in images], "split": [r.split for r in images]}),
    )
    cams = _write_cameras(staging, images)
    scan, offset, posed = _write_frame(staging, name, records)
    n_train = len(records_in(images, "train"))
    meta: dict[str, Any] = {
        "name": name,
        "format": fmt,
        "units": records.units,
        "counts": {
            "images": len(images),
            "train": n_train,
            "query": len(images) - n_train,
            "with_ground_truth": posed,
            "with_intrinsics": cams,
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


def _write_cameras(staging: Path, images: Sequence[ImageRecord]) -> int:
    """cameras.csv of the images with intrinsics (its header only where none has them); how
    many have them."""
    rows = [
        {
            "image": r.name,
            "model": r.camera.model,
            "width": r.camera.width,
            "height": r.camera.height,
            "params": " ".join(f"{p:.10g}" for p in r.camera.params),
        }
        for r in images
        if r.camera is not None
    ]
    write_csv(staging / LAYOUT["cameras"], pd.DataFrame(rows, columns=CAMERA_COLUMNS))
    return len(rows)


def _write_frame(staging: Path, name: str, records: DatasetRecords) -> tuple[Any, Any, int]:
    """gt_poses.csv and scanner.ply in the dataset's local frame (descloc.utils.frame): the
    scan's rounded centre where its coordinates are too large for float32, else the ground
    truth's camera centres'; 0 where small. Returns the scan read (None without one), the
    frame's offset and how many images have ground truth."""
    from descloc.datasets.scan import read_scan
    from descloc.pointcloud.formats import PointCloud, write_ply

    posed = [r for r in records.images if r.cam_from_world is not None]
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
    return scan, offset, len(posed)
