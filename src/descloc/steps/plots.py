"""Rule ``plots``: the cumulative error curves of every method and a top view of the map with
the true and estimated camera positions.

A dataset without ground truth (``dataset.json`` ``files.gt_poses`` false: a user's own photos)
has no errors: the top view then shows the map, the train cameras of the SfM ``model`` and the
estimates, and there is no cumulative error plot (``errors`` and ``cumulative`` left out)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from descloc.datasets.base import has_file, images_in, read_gt_poses, read_meta, read_split
from descloc.errors import InputError
from descloc.evaluation.error_plots import (
    plot_cumulative_errors,
    plot_top_view,
    registered_poses,
    sfm_poses,
)
from descloc.pointcloud.formats import read_point_cloud
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    map: PathLike,  # noqa: A002  (the rule's input name)
    poses: Sequence[PathLike],
    split: PathLike,
    meta: PathLike,
    top_view: PathLike,
    errors: PathLike | None = None,
    gt_poses: PathLike | None = None,
    cumulative: PathLike | None = None,
    model: PathLike | None = None,
    log: PathLike | None = None,
) -> list[Path]:
    """The figures from the ``map``, one poses.csv per method of ``options["methods"]`` and
    the dataset's ``split`` and ``meta``; returns the PNGs written.

    With ground truth (``meta``'s ``files.gt_poses``, :func:`has_file`): ``errors``
    (errors.csv) and ``gt_poses`` are required, and both the ``cumulative`` error curves and
    the ``top_view`` are written (train cameras at their ground truth). Without: ``errors``
    and ``gt_poses`` are not read, ``cumulative`` must be left out (there are no errors to
    plot) and only the ``top_view`` is written, its train cameras from the SfM ``model`` (a
    COLMAP model in the map's frame) where one is given."""
    with job_logging(log, step="plots", dataset=options["dataset"]):
        info = read_meta(meta)
        unit = info.get("units", "model units")
        table = read_split(split)
        est = {m: registered_poses(Path(p)) for m, p in zip(options["methods"], poses, strict=True)}
        written = []
        if has_file(info, "gt_poses"):
            if errors is None or gt_poses is None or cumulative is None:
                raise InputError(
                    f"plots: {meta} says the dataset has ground truth: give errors, gt_poses "
                    "and cumulative"
                )
            gt = read_gt_poses(gt_poses)
            written.append(plot_cumulative_errors(pd.read_csv(errors), Path(cumulative), unit=unit))
            train_poses = None  # the ground truth's
        else:
            if cumulative is not None:
                raise InputError(
                    f"plots: {meta} says the dataset has no ground truth, so no errors: "
                    "leave cumulative out"
                )
            gt = None
            train_poses = sfm_poses(Path(model)) if model is not None else {}
        written.append(
            plot_top_view(
                read_point_cloud(Path(map)).points,
                gt,
                est,
                Path(top_view),
                train=images_in(table, "train"),
                queries=images_in(table, "query"),
                train_poses=train_poses,
                unit=unit,
                dataset=info.get("name", options["dataset"]),
            )
        )
    return written
