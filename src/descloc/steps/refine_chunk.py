"""Rule ``refine_chunk``: one chunk of the Descriptor-Matcher's poses refined against the
coloured dense map by rendering and matching (:mod:`descloc.localization.render_match`), and
verified: a pose the map's render does not support is reported unregistered, with the reason.
The forest is not run again; a query's ``seconds`` is the Descriptor-Matcher's plus the
refinement's."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import pycolmap

from descloc.datasets.base import has_file, read_cameras, read_meta
from descloc.localization.localizers import query_camera
from descloc.localization.render_match import load_render_matcher, refine_located, refine_options
from descloc.localization.results import QueryResult, read_poses, write_inliers, write_results
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
logger = logging.getLogger(__name__)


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
        matcher = load_render_matcher(map, map_report, settings)
        known = read_cameras(cameras) if has_file(read_meta(meta), "cameras") else None
        sfm = pycolmap.Reconstruction(str(model)) if known is None else None
        results = refine_located(
            matcher,
            rows,
            image_of=lambda name: Path(images) / name,
            camera_of=lambda name: query_camera(name, known, sfm),
        )
        write_results(Path(chunk), results)
        write_inliers(Path(inliers), results)
    return results
