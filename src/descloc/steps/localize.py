"""Rule ``localize``: a method's chunks merged into ``poses.csv`` and ``details.csv``."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from descloc.data import read_meta
from descloc.localization.results import merge_chunks
from descloc.utils.frame import offset_of
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    chunks: Sequence[PathLike],
    meta: PathLike,
    poses: PathLike,
    details: PathLike,
    log: PathLike | None = None,
) -> pd.DataFrame:
    """``poses`` (one row per query: image, registered, pose, inliers, matches, seconds) and
    ``details`` (the same with the timing split and the reason a query failed), sorted by
    image; chunks without queries add no rows. The chunks are in the map's local frame;
    ``poses`` and ``details`` in the user's, with the camera centres (``meta``'s
    ``frame_offset`` added: :func:`~descloc.localization.results.to_user_frame`). Options:
    ``dataset``, ``method``."""
    step = f"localize {options['method']}"
    with job_logging(log, step=step, dataset=options["dataset"]):
        offset = offset_of(read_meta(meta))
        return merge_chunks(
            [Path(p) for p in chunks], Path(poses), Path(details), frame_offset=offset
        )
