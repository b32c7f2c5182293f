"""2D features: COLMAP's SIFT, from the one extractor configuration the sparse stage uses.

The train images' keypoints are the ones in the sparse stage's ``database.db`` (the model's
tracks index them); a query is extracted later with :func:`extract_sift` and the same
:class:`~descloc.sparse.SparseOptions`, which runs the same COLMAP code path (image reader,
downscaling, SIFT) into a scratch database, so a query's features are exactly what SfM would
have extracted from it (tested)."""

from __future__ import annotations

import sqlite3
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pycolmap

from descloc.sparse import SparseOptions, sift_extraction_options


@dataclass
class Features2D:
    """One image's SIFT: (N, 2) float32 keypoints in COLMAP pixels (top-left pixel centre at
    (0.5, 0.5)), (N,) float32 scales and (N, 128) uint8 descriptors."""

    points2D: np.ndarray
    scales: np.ndarray
    descriptors: np.ndarray

    def __len__(self) -> int:
        return int(self.points2D.shape[0])


def _from_rows(kp_blob: bytes, kp_cols: int, desc_blob: bytes) -> Features2D:
    kp = np.frombuffer(kp_blob, dtype=np.float32).reshape(-1, kp_cols)
    desc = np.frombuffer(desc_blob, dtype=np.uint8).reshape(-1, 128)
    if kp_cols >= 6:  # affine shape a11 a12 a21 a22: scale = sqrt(|det|)
        scales = np.sqrt(np.abs(kp[:, 2] * kp[:, 5] - kp[:, 3] * kp[:, 4]))
    elif kp_cols == 4:  # x, y, scale, orientation
        scales = kp[:, 2]
    else:
        scales = np.ones(kp.shape[0], dtype=np.float32)
    return Features2D(kp[:, :2].copy(), scales.astype(np.float32), desc.copy())


def read_database_features(database: Path, names: Iterable[str]) -> dict[str, Features2D]:
    """The SIFT features of ``names`` stored in a COLMAP database, read through SQLite in
    read-only mode (opening it with COLMAP would write to it and make every later step look
    out of date); KeyError names a missing image."""
    database = Path(database)
    if not database.is_file():
        raise FileNotFoundError(f"No COLMAP database at {database}")
    con = sqlite3.connect(f"file:{database.resolve()}?mode=ro", uri=True)
    try:
        ids = dict(con.execute("SELECT name, image_id FROM images"))
        out = {}
        for name in names:
            if name not in ids:
                raise KeyError(f"{database}: no image named {name!r}")
            k = con.execute(
                "SELECT cols, data FROM keypoints WHERE image_id = ?", (ids[name],)
            ).fetchone()
            d = con.execute(
                "SELECT data FROM descriptors WHERE image_id = ?", (ids[name],)
            ).fetchone()
            if k is None or d is None or k[1] is None:
                out[name] = Features2D(
                    np.zeros((0, 2), np.float32),
                    np.zeros(0, np.float32),
                    np.zeros((0, 128), np.uint8),
                )
                continue
            out[name] = _from_rows(k[1], int(k[0]), d[0])
        return out
    finally:
        con.close()


def extract_sift(
    image_dir: Path, names: list[str], *, options: SparseOptions
) -> dict[str, Features2D]:
    """COLMAP SIFT of ``names`` (relative to ``image_dir``) with the sparse stage's settings."""
    image_dir = Path(image_dir)
    for name in names:
        if not (image_dir / name).is_file():
            raise FileNotFoundError(f"No image at {image_dir / name}")
    with tempfile.TemporaryDirectory(prefix="descloc-sift-") as tmp:
        database = Path(tmp) / "features.db"
        pycolmap.extract_features(
            database,
            image_dir,
            image_names=names,
            camera_mode=pycolmap.CameraMode.PER_IMAGE,
            extraction_options=sift_extraction_options(options),
            device=pycolmap.Device.cpu,
        )
        return read_database_features(database, names)


__all__ = ["Features2D", "extract_sift", "read_database_features"]
