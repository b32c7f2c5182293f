"""Rule ``plots``: the cumulative error curves of every method and a top view of the map with
the true and estimated camera positions."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from descloc.datasets.base import images_in, read_gt_poses, read_meta, read_split, units_of
from descloc.evaluation.error_plots import plot_cumulative_errors, plot_top_view, registered_poses
from descloc.pointcloud.formats import read_point_cloud
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    errors: PathLike,
    map: PathLike,  # noqa: A002  (the rule's input name)
    poses: Sequence[PathLike],
    split: PathLike,
    gt_poses: PathLike,
    meta: PathLike,
    cumulative: PathLike,
    top_view: PathLike,
    log: PathLike | None = None,
) -> list[Path]:
    """Both figures from ``errors`` (errors.csv), the ``map``, one poses.csv per method of
    ``options["methods"]`` and the dataset's ``split``, ``gt_poses`` and ``meta``."""
    with job_logging(log, step="plots", dataset=options["dataset"]):
        unit = units_of(read_meta(meta))
        table = read_split(split)
        gt = read_gt_poses(gt_poses)
        a = plot_cumulative_errors(pd.read_csv(errors), Path(cumulative), unit=unit)
        est = {m: registered_poses(Path(p)) for m, p in zip(options["methods"], poses, strict=True)}
        b = plot_top_view(
            read_point_cloud(Path(map)).points,
            gt,
            est,
            Path(top_view),
            train=images_in(table, "train"),
            queries=images_in(table, "query"),
        )
    return [a, b]
