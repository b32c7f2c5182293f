"""Reader of the embedded synthetic scene written by :func:`descloc.synthetic.scene.generate_scene`.

Every number must be finite: a NaN or infinity in ``scene.json``'s intrinsics (``width
height fx fy cx cy``) or in a pose of ``poses.csv`` is an error naming the file and the key,
or the line and the image.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from descloc.data import SPLITS, Camera, DatasetRecords, ImageRecord
from descloc.datasets.folder import require_finite
from descloc.errors import InputError, MissingInputError
from descloc.utils.geometry import Pose

INTRINSIC_KEYS = ("width", "height", "fx", "fy", "cx", "cy")
POSE_COLUMNS = ("qw", "qx", "qy", "qz", "tx", "ty", "tz")


def _number(meta: Mapping[str, Any], key: str, path: Path) -> float:
    """``meta[key]`` as a finite float."""
    if key not in meta:
        raise InputError(f"{path}: no {key!r} entry")
    try:
        value = float(meta[key])
    except (TypeError, ValueError):
        raise InputError(f"{path}: {key!r} is not a number ({meta[key]!r})") from None
    return float(require_finite(value, path, repr(key)))


def read(root: Path) -> DatasetRecords:
    """Images, official split, ground-truth poses, pinhole intrinsics and depth of a scene."""
    root = Path(root)
    meta_path, poses_path = root / "scene.json", root / "poses.csv"
    for path in (meta_path, poses_path):
        if not path.is_file():
            raise MissingInputError(f"Synthetic scene: no {path.name} at {path}")
    try:
        meta = json.loads(meta_path.read_text())  # accepts NaN / Infinity: checked below
    except json.JSONDecodeError as e:
        raise InputError(f"{meta_path}: not valid JSON ({e})") from None
    w, h, fx, fy, cx, cy = (_number(meta, key, meta_path) for key in INTRINSIC_KEYS)
    camera = Camera(model="PINHOLE", width=int(w), height=int(h), params=(fx, fy, cx, cy))
    df = pd.read_csv(poses_path, dtype={"image": str, "split": str})
    missing = [c for c in ("image", "split", *POSE_COLUMNS) if c not in df.columns]
    if missing:
        raise InputError(f"{poses_path}: missing columns {missing}")
    images = []
    for i, row in enumerate(df.itertuples(index=False)):
        where = f"{poses_path}:{i + 2}"  # line 1 is the header
        if not isinstance(row.image, str) or not row.image:
            raise InputError(f"{where}: no image name")
        if row.split not in SPLITS:
            raise InputError(f"{where}: image {row.image!r} has split {row.split!r}")
        try:
            values = [float(getattr(row, c)) for c in POSE_COLUMNS]
        except (TypeError, ValueError):
            raise InputError(f"{where}: image {row.image!r} has a non-numeric pose") from None
        q, t = values[:4], values[4:]
        require_finite(values, f"{where}: image {row.image!r}", "pose (qw qx qy qz tx ty tz)")
        try:
            pose = Pose.from_quat_t(q, t)
        except ValueError as e:  # a zero quaternion
            raise InputError(f"{where}: image {row.image!r}: {e}") from None
        stem = row.image[: -len(".jpg")] if row.image.endswith(".jpg") else row.image
        depth = root / "depth" / f"{stem}.png"
        images.append(
            ImageRecord(
                name=row.image,
                source=root / "images" / row.image,
                split=row.split,
                cam_from_world=pose,
                camera=camera,
                depth=depth if depth.is_file() else None,
            )
        )
    scanner = root / "scanner.ply"
    return DatasetRecords(
        images=images,
        units="m",
        scanner=scanner if scanner.is_file() else None,
        depth_scale=float(meta.get("depth", {}).get("scale_m", 0.001)),
        extra={"synthetic": {"seed": meta.get("seed"), "extent": meta.get("extent")}},
    )
