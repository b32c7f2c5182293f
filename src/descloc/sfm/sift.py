"""2D features: COLMAP's SIFT, from the one extractor configuration the sparse stage uses.

The train images' keypoints are the ones in the sparse stage's ``database.db`` (the model's
tracks index them); a query is extracted later by :class:`SiftExtractor` with the same
:class:`SiftOptions` (the sparse stage's: :attr:`~descloc.sfm.incremental.SparseOptions.sift`):
the steps of COLMAP's feature extraction controller (grey-scale read, ``Bitmap.thumbnail`` to
``max_image_size``, COLMAP's SIFT extractor, keypoints scaled back to the original image), in
process, so a query's features are exactly what SfM
would have extracted from it (tested against the database) without a scratch database and a
new extractor per image."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pycolmap


@dataclass(kw_only=True)
class SiftOptions:
    """COLMAP's SIFT as the project runs it: the sparse stage's settings (config section
    sparse) for the train images, the same for a query (the Descriptor-Matcher's may start at
    a later octave)."""

    max_image_size: int = 1200  # SIFT runs on images downscaled to at most this size
    max_num_features: int = 8192  # features per image
    # the pyramid's first octave: -1 (COLMAP's default, SfM's) starts from the image doubled;
    # a later one drops the finest octaves and keeps the same coarsest one
    first_octave: int = -1
    num_threads: int = 2


def sift_extraction_options(options: SiftOptions) -> pycolmap.FeatureExtractionOptions:
    """The one SIFT configuration of the project: SfM, training pairs and queries all use it."""
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = options.max_image_size
    extraction.num_threads = options.num_threads
    extraction.sift.max_num_features = options.max_num_features
    default = extraction.sift.first_octave
    if options.first_octave != default:  # octaves first_octave .. the default's coarsest
        num = extraction.sift.num_octaves - (options.first_octave - default)
        if options.first_octave < default or num < 1:
            raise ValueError(
                f"SIFT first_octave {options.first_octave}: must be {default} .. "
                f"{default + extraction.sift.num_octaves - 1}"
            )
        extraction.sift.first_octave = options.first_octave
        extraction.sift.num_octaves = num
    return extraction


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


class SiftExtractor:
    """COLMAP's CPU SIFT with the project's one configuration, created once and reused."""

    def __init__(self, options: SiftOptions) -> None:
        self.options = options
        self._extractor = pycolmap.FeatureExtractor.create(
            sift_extraction_options(options), pycolmap.Device.cpu
        )

    @staticmethod
    def read(path: Path) -> pycolmap.Bitmap:
        """The image as COLMAP's image reader loads it for SIFT (grey scale)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"No image at {path}")
        bitmap = pycolmap.Bitmap.read(str(path), False)
        if bitmap.is_empty or bitmap.width == 0:
            raise ValueError(f"{path}: not an image COLMAP can read")
        return bitmap

    def extract(self, bitmap: pycolmap.Bitmap) -> Features2D:
        """SIFT of a read image (which is downscaled in place), keypoints in its own pixels."""
        width, height = bitmap.width, bitmap.height
        bitmap.thumbnail(self.options.max_image_size)
        keypoints, descriptors = self._extractor.extract(bitmap)
        # COLMAP's ScaleKeypoints: float factors original / extracted size, applied per keypoint
        sx = float(np.float32(width) / np.float32(bitmap.width))
        sy = float(np.float32(height) / np.float32(bitmap.height))
        rows = np.empty((len(keypoints), 6), dtype=np.float32)
        for i, kp in enumerate(keypoints):
            if sx != 1.0 or sy != 1.0:
                kp.rescale(sx, sy)
            rows[i] = (kp.x, kp.y, kp.a11, kp.a12, kp.a21, kp.a22)
        desc = np.asarray(descriptors.data, dtype=np.uint8).reshape(-1, 128)
        return _from_rows(rows.tobytes(), 6, desc.tobytes())


__all__ = ["Features2D", "SiftExtractor", "read_database_features"]
