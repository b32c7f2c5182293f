"""Rule ``localize_chunk``: one chunk of the queries localized by one localizer of the method
registry (:mod:`descloc.localization.methods`: the paper's Descriptor-Matcher, the SfM
baseline, or an installed one); one row per query, failures recorded."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.localization import localizers as loc
from descloc.localization import methods
from descloc.localization.results import (
    QueryResult,
    chunk_queries,
    write_features,
    write_inliers,
    write_results,
)
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
logger = logging.getLogger(__name__)


def main(
    options: Mapping[str, Any],
    *,
    chunk: PathLike,
    inliers: PathLike,
    query_features: PathLike,
    threads: int = 1,
    log: PathLike | None = None,
    **inputs: PathLike,
) -> list[QueryResult]:
    """Localize the queries of chunk ``options["chunk"]`` of ``options["chunks"]`` by
    ``options["method"]``, built from the job's ``inputs``
    (:func:`~descloc.localization.methods.job_inputs`: the dataset's ``split``, ``cameras``,
    ``meta``, ``images`` and the SfM ``model``, and the method's own trained files: the
    Descriptor-Matcher's ``matcher`` and ``features``, the SfM baseline's ``index``).
    Intrinsics come from ``cameras`` where ``meta`` says the dataset has them, else from the
    SfM ``model``. Writes ``chunk`` (the poses with timings and reasons), ``inliers`` (the
    registered queries' inlier matches) and ``query_features`` (each query's SIFT, which a
    refiner reuses; ``features`` is the Descriptor-Matcher's input, the 3D features). Options:
    :func:`~descloc.localization.methods.job_options` with ``chunk`` and ``chunks``."""
    method = methods.get(options["method"])
    if not method.localizes:
        raise ValueError(f"{method.name} refines {method.refines}: rule refine_chunk runs it")
    k, n = int(options["chunk"]), int(options["chunks"])
    with job_logging(log, step=f"localize {method.name} {k}", dataset=options["dataset"]):
        names = chunk_queries(Path(inputs["split"]), k, n)
        if not names:
            logger.warning("chunk %d of %d has no queries (fewer queries than chunks)", k, n)
        built = method.build(inputs, options, threads)
        results = loc.localize_files(
            built.localizer,
            [(name, Path(inputs["images"]) / name) for name in names],
            camera_of=loc.query_cameras(inputs["cameras"], inputs["meta"], inputs["model"]),
            options=built.options,
        )
        write_results(Path(chunk), results)
        write_inliers(Path(inliers), results)
        write_features(Path(query_features), results)
    return results
