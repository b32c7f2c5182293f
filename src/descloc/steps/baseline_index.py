"""Rule ``baseline_index``: the SfM baseline's search index over the sparse model's train
observations (their SIFT descriptors from the SfM database)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.data import images_in, read_split
from descloc.localization.localizers import baseline_options
from descloc.localization.sfm_baseline import BaselineIndex
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    model: PathLike,
    database: PathLike,
    split: PathLike,
    index: PathLike,
    log: PathLike | None = None,
) -> Path:
    """Build the index of the train images of ``split`` (options: ``dataset``, ``seed`` and
    the config section ``localize`` with its ``baseline`` subsection) and save it."""
    with job_logging(log, step="baseline_index", dataset=options["dataset"]):
        train = set(images_in(read_split(split), "train"))
        built = BaselineIndex.build(
            Path(model),
            Path(database),
            train,
            baseline_options(options, threads=1, seed=int(options["seed"])),
        )
        return built.save(Path(index))
