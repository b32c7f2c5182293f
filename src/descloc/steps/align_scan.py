"""Rule ``align_scan`` (``align.method: scan``): the reconstruction registered to the dataset's
scan without ground-truth poses. The fused MVS cloud (COLMAP's frame and units) is registered
to ``scanner.ply`` (metres) by a similarity (:mod:`descloc.pointcloud.registration`: open3d
FPFH + RANSAC over a scale search, then ICP with scale and point to plane); the sparse model
and the MVS cloud are written in the scan's frame, and every later step reads them from
``results/{dataset}/align/``. A poor or ambiguous registration stops the run with the check
that failed; ``alignment.json`` is written only for an accepted one."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap

from descloc.data import has_file, read_meta
from descloc.errors import InputError
from descloc.pointcloud.formats import PointCloud, read_point_cloud, write_ply
from descloc.pointcloud.registration import (
    RegistrationError,
    register_similarity,
    registration_options,
)
from descloc.utils.frame import offset_of, points_to_local, points_to_user
from descloc.utils.io import write_json, write_model
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
logger = logging.getLogger(__name__)


def _initial_to_local(initial: Mapping[str, Any], offset: np.ndarray) -> dict[str, Any]:
    """``align.scan_initial`` (in the scan's frame, the user's) in the local frame of the
    ingested scan: its ``translation`` or ``scan_points`` less the frame offset."""
    out = dict(initial)
    if "translation" in out:
        out["translation"] = points_to_local(out["translation"], offset).tolist()
    if "scan_points" in out:
        out["scan_points"] = points_to_local(out["scan_points"], offset).tolist()
    return out


def main(
    options: Mapping[str, Any],
    *,
    model: PathLike,
    fused: PathLike,
    scanner: PathLike,
    meta: PathLike,
    aligned_model: PathLike,
    aligned_fused: PathLike,
    alignment: PathLike,
    threads: int = 1,
    log: PathLike | None = None,
) -> dict[str, Any]:
    """Register ``fused`` (the MVS cloud of the sparse ``model``) to ``scanner`` and write
    ``aligned_model``, ``aligned_fused`` and the report ``alignment``. ``meta`` must say the
    dataset has a scan. Options: ``dataset``, ``seed``, the sections ``align`` and
    ``deterministic``."""
    dataset = options["dataset"]
    with job_logging(log, step="align_scan", dataset=dataset):
        if not has_file(read_meta(meta), "scanner"):
            raise InputError(
                f"Dataset {dataset!r}: align.method scan needs a scan, and {meta} says the "
                "dataset has none (a scan.* file in the dataset folder, or its `scanner:` key)"
            )
        settings = registration_options(options, seed=int(options["seed"]), threads=threads)
        offset = offset_of(read_meta(meta))
        if settings.initial is not None:  # given in the scan's own frame: into the local one
            settings = replace(settings, initial=_initial_to_local(settings.initial, offset))
        cloud = read_point_cloud(Path(fused))
        scan = read_point_cloud(Path(scanner))
        logger.info(
            "%s: registering the MVS cloud (%d points) to the scan (%d points)",
            dataset, len(cloud), len(scan),
        )  # fmt: skip
        try:
            reg = register_similarity(cloud.points, scan.points, settings)
        except RegistrationError as err:
            raise InputError(
                f"Dataset {dataset!r}: the MVS cloud {fused} could not be registered to the "
                f"scan {scanner}: {err}. Give align.scan_initial (a start, or three or more "
                "corresponding points) in the dataset's overrides, or check that the scan "
                "shows what the photos show"
            ) from None
        rec = pycolmap.Reconstruction(str(model))
        sim = pycolmap.Sim3d(
            reg.scale, pycolmap.Rotation3d(reg.rotation), np.asarray(reg.translation)
        )
        rec.transform(sim)
        write_ply(Path(aligned_fused), PointCloud(reg.apply(cloud.points), cloud.colors))
        write_model(rec, aligned_model)
        quat = sim.rotation.quat  # x, y, z, w
        report = {
            "aligned": True,
            "method": "scan",
            "scale": reg.scale,
            "rotation_wxyz": [float(quat[3]), *(float(v) for v in quat[:3])],
            # x_scan = scale R x_model + translation, in the scan's own (the user's) frame;
            # the aligned files are in the local frame, less frame_offset (utils/frame.py)
            "translation": [float(v) for v in points_to_user(reg.translation, offset)],
            "frame_offset": [float(v) for v in offset],
            "fitness": reg.fitness,
            "inlier_rmse": reg.inlier_rmse,
            "overlap": reg.overlap,
            "threshold": reg.threshold,
            "registered": sum(1 for im in rec.images.values() if im.has_pose),
            "images": rec.num_images(),
            "registration": reg.report,
        }
        logger.info(
            "%s: aligned to the scan: scale %.6g, fitness %.3f, inlier RMSE %.3g, overlap %.3f",
            dataset, reg.scale, reg.fitness, reg.inlier_rmse, reg.overlap,
        )  # fmt: skip
        write_json(alignment, report)
    return report
