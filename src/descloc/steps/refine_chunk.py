"""Rule ``refine_chunk``: one chunk of the Descriptor-Matcher's poses refined against the
coloured dense map by rendering and matching (:mod:`descloc.localization.render_match`), and
verified: a pose the map's render does not support is reported unregistered, with the reason.
The forest is not run again; a query's ``seconds`` is the Descriptor-Matcher's plus the
refinement's."""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import pycolmap

from descloc.datasets.base import has_file, read_cameras, read_meta
from descloc.errors import InputError
from descloc.localization.localizers import query_camera
from descloc.localization.render_match import RenderMatcher, read_grey, refine_options
from descloc.localization.results import (
    QueryResult,
    is_registered,
    read_poses,
    write_inliers,
    write_results,
)
from descloc.pointcloud.formats import read_point_cloud
from descloc.utils.geometry import Pose
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
logger = logging.getLogger(__name__)


def _spacing(report: PathLike) -> float:
    with open(report) as fh:
        value = json.load(fh).get("median_spacing")
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InputError(f"{report}: median_spacing must be a positive number, got {value!r}")
    return float(value)


def main(
    options: Mapping[str, Any],
    *,
    located: PathLike,
    map: PathLike,  # noqa: A002  (the rule's input name)
    map_report: PathLike,
    cameras: PathLike,
    meta: PathLike,
    images: PathLike,
    model: PathLike,
    chunk: PathLike,
    inliers: PathLike,
    threads: int = 1,
    log: PathLike | None = None,
) -> list[QueryResult]:
    """Refine every registered pose of ``located`` (a Descriptor-Matcher chunk) against
    ``map`` (its spacing from ``map_report``); a query the Descriptor-Matcher did not
    register stays unregistered with its reason. Intrinsics come from ``cameras`` where
    ``meta`` says the dataset has them, else from the SfM ``model``. Writes ``chunk`` (same
    columns as a localize chunk: poses, timings, reasons) and ``inliers`` (the refined
    inlier matches). Options: ``dataset``, ``chunk``, ``seed``, ``refine`` (the section)."""
    with job_logging(log, step=f"refine {options['chunk']}", dataset=options["dataset"]):
        settings = refine_options(options["refine"], seed=int(options["seed"]))
        cv2.setNumThreads(max(int(threads), 1))
        rows = read_poses(Path(located), columns=["image", "registered", "qw", "qx", "qy",
                                                  "qz", "tx", "ty", "tz", "seconds"])  # fmt: skip
        cloud = read_point_cloud(Path(map))
        if cloud.colors is None:
            raise InputError(
                f"{map}: the map has no colours, which the refinement renders; set "
                f"refine: {{enabled: false}} in the dataset's overrides to leave it out"
            )
        matcher = RenderMatcher(cloud.points, cloud.colors, _spacing(map_report), settings)
        known = read_cameras(cameras) if has_file(read_meta(meta), "cameras") else None
        sfm = pycolmap.Reconstruction(str(model)) if known is None else None
        results = []
        for row in rows.itertuples(index=False):
            name = str(row.image)
            before = float(row.seconds)
            if not is_registered(row.registered):
                reason = row.reason if isinstance(getattr(row, "reason", ""), str) else ""
                results.append(
                    QueryResult(name, False, seconds=before, reason=f"descriptor_matcher: {reason}")
                )
                continue
            pose = Pose.from_quat_t([row.qw, row.qx, row.qy, row.qz], [row.tx, row.ty, row.tz])
            t0 = time.perf_counter()
            image = read_grey(Path(images) / name)
            read_s = time.perf_counter() - t0
            ref = matcher.refine(image, query_camera(name, known, sfm), pose)
            timing = {"read": read_s, **ref.seconds}
            total = before + sum(timing.values())
            if ref.registered:
                assert ref.cam_from_world is not None
                r = QueryResult(
                    name, True, ref.cam_from_world.R, ref.cam_from_world.t,
                    inliers=ref.inliers, matches=ref.matches, seconds=total, timing=timing,
                    inlier_points2D=ref.inlier_points2D, inlier_points3D=ref.inlier_points3D,
                )  # fmt: skip
            else:
                logger.warning("%s: rejected by the render check (%s)", name, ref.reason)
                r = QueryResult(name, False, seconds=total, timing=timing, reason=ref.reason)
            logger.info(
                "%s: %s, %d inliers (first round %d), %d rounds, %.2f s", name,
                "refined" if ref.registered else "rejected", ref.inliers, ref.first_inliers,
                ref.rounds, sum(timing.values()),
            )  # fmt: skip
            results.append(r)
        write_results(Path(chunk), results)
        write_inliers(Path(inliers), results)
    return results
