"""Sparse reconstruction (structure from motion) with pycolmap: SIFT, matching, incremental
mapping."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pycolmap

from descloc.datasets.base import Camera

logger = logging.getLogger(__name__)


@dataclass(kw_only=True)
class SparseOptions:
    """Options of :func:`reconstruct_sparse`."""

    max_image_size: int = 1600
    max_num_features: int = 8192
    matcher: Literal["exhaustive", "sequential"] = "exhaustive"
    num_threads: int = 2
    seed: int = 0


def _camera_groups(
    image_names: list[str], cameras: Mapping[str, Camera]
) -> list[tuple[Camera, list[str]]]:
    """Images grouped by identical intrinsics, in order of first appearance."""
    groups: dict[Camera, list[str]] = {}
    for name in image_names:
        if name not in cameras:
            raise KeyError(f"No camera given for image {name!r}")
        groups.setdefault(cameras[name], []).append(name)
    return list(groups.items())


def reconstruct_sparse(
    image_dir: Path,
    work_dir: Path,
    *,
    image_names: list[str],
    cameras: dict[str, Camera] | None = None,
    options: SparseOptions,
) -> pycolmap.Reconstruction:
    """Run COLMAP SIFT extraction, matching and incremental mapping on ``image_names`` (relative
    to ``image_dir``); returns the model with the most registered images.

    With ``cameras``, images with equal intrinsics share one camera and the intrinsics are
    held fixed; without, COLMAP guesses one SIMPLE_RADIAL camera per image and refines it.
    ``work_dir`` receives ``database.db`` (rebuilt on every call) and ``sparse/<k>/`` models.
    """
    if not image_names:
        raise ValueError("reconstruct_sparse: no images given")
    image_dir, work_dir = Path(image_dir), Path(work_dir)
    for name in image_names:
        if not (image_dir / name).is_file():
            raise FileNotFoundError(f"No image at {image_dir / name}")
    work_dir.mkdir(parents=True, exist_ok=True)
    database = work_dir / "database.db"
    for stale in (database, work_dir / "database.db-wal", work_dir / "database.db-shm"):
        stale.unlink(missing_ok=True)
    pycolmap.set_random_seed(options.seed)
    t0 = time.perf_counter()

    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = options.max_image_size
    extraction.num_threads = options.num_threads
    extraction.sift.max_num_features = options.max_num_features
    if cameras is None:
        pycolmap.extract_features(
            database,
            image_dir,
            image_names=image_names,
            camera_mode=pycolmap.CameraMode.AUTO,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
        )
    else:
        for camera, names in _camera_groups(image_names, cameras):
            reader = pycolmap.ImageReaderOptions()
            reader.camera_model = camera.model
            reader.camera_params = ",".join(f"{p:.17g}" for p in camera.params)
            pycolmap.extract_features(
                database,
                image_dir,
                image_names=names,
                camera_mode=pycolmap.CameraMode.SINGLE,
                reader_options=reader,
                extraction_options=extraction,
                device=pycolmap.Device.cpu,
            )
    t1 = time.perf_counter()

    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = options.num_threads
    if options.matcher == "exhaustive":
        pycolmap.match_exhaustive(database, matching_options=matching, device=pycolmap.Device.cpu)
    elif options.matcher == "sequential":
        pairing = pycolmap.SequentialPairingOptions()
        pairing.num_threads = options.num_threads
        pycolmap.match_sequential(
            database, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu
        )
    else:
        raise ValueError(f"Unknown matcher: {options.matcher!r}")
    t2 = time.perf_counter()

    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.num_threads = options.num_threads
    mapping.random_seed = options.seed
    mapping.mapper.num_threads = options.num_threads
    mapping.mapper.random_seed = options.seed
    mapping.triangulation.random_seed = options.seed
    if cameras is not None:  # known intrinsics: keep them fixed
        mapping.ba_refine_focal_length = False
        mapping.ba_refine_principal_point = False
        mapping.ba_refine_extra_params = False
        mapping.mapper.abs_pose_refine_focal_length = False
        mapping.mapper.abs_pose_refine_extra_params = False
    sparse_dir = work_dir / "sparse"
    sparse_dir.mkdir(exist_ok=True)
    models = pycolmap.incremental_mapping(database, image_dir, sparse_dir, options=mapping)
    t3 = time.perf_counter()
    if not models:
        raise RuntimeError(f"COLMAP reconstructed no model from {len(image_names)} images")
    best = max(models.values(), key=lambda r: r.num_reg_images())
    logger.info(
        "sparse: %d/%d images registered (%d models, %d points); extract %.1f s, match %.1f s, "
        "map %.1f s",
        best.num_reg_images(),
        len(image_names),
        len(models),
        best.num_points3D(),
        t1 - t0,
        t2 - t1,
        t3 - t2,
    )
    return best
