"""Rule ``refine_chunk``: one chunk of another method's poses refined by a refiner of the
method registry (:mod:`descloc.localization.methods`): the shipped one refines the
Descriptor-Matcher's against the coloured dense map by rendering and matching
(:mod:`descloc.localization.render_match`), fits them to the SfM points by guided matching,
and verifies them: a pose the map's render does not support is reported unregistered, with
the reason. The localizer is not run again; a
query's ``seconds`` is the localizer's plus the refinement's."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.errors import InputError
from descloc.localization import methods
from descloc.localization.localizers import query_cameras
from descloc.localization.results import (
    LOCATED_COLUMNS,
    QueryResult,
    read_features,
    read_poses,
    write_inliers,
    write_results,
)
from descloc.sfm.sift import Features2D
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
logger = logging.getLogger(__name__)


def main(
    options: Mapping[str, Any],
    *,
    chunk: PathLike,
    inliers: PathLike,
    threads: int = 1,
    log: PathLike | None = None,
    **inputs: PathLike,
) -> list[QueryResult]:
    """Refine every registered pose of ``inputs["located"]`` (a chunk of the method that
    ``options["method"]`` refines) with the refiner built from the job's ``inputs``
    (:func:`~descloc.localization.methods.job_inputs`: the dataset's ``split``, ``cameras``,
    ``meta``, ``images`` and the SfM ``model``, ``located_features``: the photos' SIFT the
    first method extracted, and the refiner's own files: the shipped refiner's ``map``,
    ``map_report`` and, with ``refine.points: sfm``, the SfM baseline's ``index``); a query
    the first method did not register stays unregistered with its reason. Intrinsics come
    from ``cameras`` where ``meta`` says the dataset has them, else from the SfM ``model``.
    Writes ``chunk`` (same columns as a localize chunk: poses, timings, reasons) and
    ``inliers`` (the refined inlier matches). Options:
    :func:`~descloc.localization.methods.job_options` with ``chunk``."""
    method = methods.get(options["method"])
    if method.localizes:
        raise ValueError(f"{method.name} refines no method: rule localize_chunk runs it")
    with job_logging(log, step=f"refine {options['chunk']}", dataset=options["dataset"]):
        located = Path(inputs["located"])
        rows = read_poses(located, columns=LOCATED_COLUMNS)
        located_features = Path(inputs["located_features"])
        features = read_features(located_features)
        refine = method.build(inputs, options, threads)

        def features_of(name: str) -> Features2D:
            if name not in features:
                raise InputError(
                    f"{located_features}: no SIFT of query {name!r}, which {located} "
                    "registered (the two files are of different runs: rerun localize_chunk)"
                )
            return features[name]

        results = refine(
            rows,
            image_of=lambda name: Path(inputs["images"]) / name,
            camera_of=query_cameras(inputs["cameras"], inputs["meta"], inputs["model"]),
            features_of=features_of,
        )
        write_results(Path(chunk), results)
        write_inliers(Path(inliers), results)
    return results
