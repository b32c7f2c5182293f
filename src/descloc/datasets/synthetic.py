"""Reader of the embedded synthetic scene written by :func:`descloc.synthetic.generate_scene`."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from descloc.datasets.base import SPLITS, Camera, DatasetRecords, ImageRecord
from descloc.geometry import Pose


def read(root: Path) -> DatasetRecords:
    """Images, official split, ground-truth poses, pinhole intrinsics and depth of a scene."""
    root = Path(root)
    meta_path, poses_path = root / "scene.json", root / "poses.csv"
    for path in (meta_path, poses_path):
        if not path.is_file():
            raise FileNotFoundError(f"Synthetic scene: no {path.name} at {path}")
    meta = json.loads(meta_path.read_text())
    camera = Camera(
        model="PINHOLE",
        width=int(meta["width"]),
        height=int(meta["height"]),
        params=(float(meta["fx"]), float(meta["fy"]), float(meta["cx"]), float(meta["cy"])),
    )
    df = pd.read_csv(poses_path, dtype={"image": str, "split": str})
    images = []
    for row in df.itertuples(index=False):
        if row.split not in SPLITS:
            raise ValueError(f"Synthetic scene: image {row.image!r} has split {row.split!r}")
        stem = row.image[: -len(".jpg")] if row.image.endswith(".jpg") else row.image
        depth = root / "depth" / f"{stem}.png"
        images.append(
            ImageRecord(
                name=row.image,
                source=root / "images" / row.image,
                split=row.split,
                cam_from_world=Pose.from_quat_t(
                    [row.qw, row.qx, row.qy, row.qz], [row.tx, row.ty, row.tz]
                ),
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
