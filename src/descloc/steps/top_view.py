"""Rule ``top_view``: a top view of the map with the train cameras and every query's true and
estimated positions.

A dataset without ground truth (``dataset.json`` ``files.gt_poses`` false: a user's own photos)
has no errors: the top view then shows the map, the train cameras of the SfM ``model`` and the
estimates only."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from descloc.data import has_file, images_in, read_gt_poses, read_meta, read_split, units_of
from descloc.errors import InputError
from descloc.evaluation.error_plots import plot_top_view, registered_by_method, sfm_poses
from descloc.pointcloud.formats import read_point_cloud
from descloc.utils.frame import offset_of
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    map: PathLike,  # noqa: A002  (the rule's input name)
    poses: Sequence[PathLike],
    split: PathLike,
    meta: PathLike,
    model: PathLike,
    top_view: PathLike,
    gt_poses: PathLike | None = None,
    log: PathLike | None = None,
) -> Path:
    """``top_view`` from the ``map``, one poses.csv per method of ``options["methods"]`` and
    the dataset's ``split`` and ``meta``. With ground truth (``meta``'s ``files.gt_poses``,
    :func:`has_file`) ``gt_poses`` is required: the queries' true positions and the train
    cameras at their ground truth. Without, ``gt_poses`` is not read: the train cameras come
    from the SfM ``model`` (a COLMAP model in the map's frame) and no errors are drawn."""
    with job_logging(log, step="top_view", dataset=options["dataset"]):
        info = read_meta(meta)
        table = read_split(split)
        est = registered_by_method(options["methods"], poses, offset_of(info))
        if has_file(info, "gt_poses"):
            if gt_poses is None:
                raise InputError(
                    f"top_view: {meta} says the dataset has ground truth: give gt_poses"
                )
            gt, train_poses = read_gt_poses(gt_poses), None  # train cameras: the ground truth's
        else:
            gt, train_poses = None, sfm_poses(Path(model))
        return plot_top_view(
            read_point_cloud(Path(map)).points,
            gt,
            est,
            Path(top_view),
            train=images_in(table, "train"),
            queries=images_in(table, "query"),
            train_poses=train_poses,
            unit=units_of(info),
            dataset=info.get("name", options["dataset"]),
        )
