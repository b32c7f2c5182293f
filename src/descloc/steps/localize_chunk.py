"""Rule ``localize_chunk``: one chunk of the queries localized by one method, the paper's
Descriptor-Matcher or the SfM baseline; one row per query, failures recorded."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pycolmap

from descloc.datasets.base import has_file, read_cameras, read_meta
from descloc.localization import localizers as loc
from descloc.localization.results import QueryResult, chunk_queries, write_inliers, write_results
from descloc.paths import LOCALIZERS
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
logger = logging.getLogger(__name__)


def main(
    options: Mapping[str, Any],
    *,
    split: PathLike,
    cameras: PathLike,
    meta: PathLike,
    images: PathLike,
    model: PathLike,
    chunk: PathLike,
    inliers: PathLike,
    matcher: PathLike | None = None,
    features: PathLike | None = None,
    index: PathLike | None = None,
    threads: int = 1,
    log: PathLike | None = None,
) -> list[QueryResult]:
    """Localize the queries of chunk ``options["chunk"]`` of ``options["chunks"]`` by
    ``options["method"]``: the Descriptor-Matcher reads ``matcher`` and ``features`` (the 3D
    features it was trained on), the SfM baseline reads ``index``. Intrinsics come from
    ``cameras`` where ``meta`` says the dataset has them, else from the SfM ``model``.
    Writes ``chunk`` (the poses with timings and reasons) and ``inliers`` (the registered
    queries' inlier matches). Options: ``dataset``, ``method``, ``chunk``, ``chunks``,
    ``seed`` and what :func:`~descloc.rule_params.localize_params` gives."""
    method, k, n = options["method"], int(options["chunk"]), int(options["chunks"])
    with job_logging(log, step=f"localize {method} {k}", dataset=options["dataset"]):
        seed = int(options["seed"])
        names = chunk_queries(Path(split), k, n)
        if not names:
            logger.warning("chunk %d of %d has no queries (fewer queries than chunks)", k, n)
        known = read_cameras(cameras) if has_file(read_meta(meta), "cameras") else None
        localizer: loc.Localizer
        if method == "descriptor_matcher":
            from descloc.keypoints3d.features import read_features3d
            from descloc.matching.matcher import load_matcher

            if matcher is None or features is None:
                raise ValueError("the Descriptor-Matcher needs matcher= and features=")
            opts = loc.localize_options(options, threads=threads, seed=seed)
            f = read_features3d(Path(features))
            localizer = loc.DescriptorMatcherLocalizer(
                load_matcher(Path(matcher), f.descriptors), f.points3D, f.descriptors, opts
            )
        elif method == "sfm_baseline":
            from descloc.localization.sfm_baseline import BaselineIndex

            if index is None:
                raise ValueError("the SfM baseline needs index=")
            opts = loc.baseline_localize_options(options, threads=threads, seed=seed)
            localizer = loc.BaselineLocalizer(
                BaselineIndex.load(Path(index)),
                loc.baseline_options(options, threads=threads, seed=seed),
            )
        else:
            raise ValueError(f"Unknown localization method: {method!r} (one of {LOCALIZERS})")
        results = loc.localize_queries(
            localizer,
            image_dir=Path(images),
            names=names,
            cameras=known,
            model=pycolmap.Reconstruction(str(model)),
            options=opts,
        )
        write_results(Path(chunk), results)
        write_inliers(Path(inliers), results)
    return results
