"""Rule ``view3d``: a self-contained 3D HTML view of the dataset: the dense map, the train
cameras of the SfM model, and each query's ground-truth and estimated cameras per method."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pycolmap

from descloc.data import (
    has_file,
    images_in,
    read_cameras,
    read_gt_poses,
    read_meta,
    read_split,
    units_of,
)
from descloc.evaluation.error_plots import registered_by_method
from descloc.evaluation.scene_view import model_cameras, view_figure, write_view
from descloc.localization.localizers import query_camera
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
    gt_poses: PathLike,
    meta: PathLike,
    model: PathLike,
    cameras: PathLike,
    view: PathLike,
    log: PathLike | None = None,
) -> Path:
    """The view of ``map`` written to ``view``. Train cameras: the train images the SfM
    ``model`` (in the dataset's frame) registered, with its poses and cameras, whether or
    not the dataset has ground truth. Queries: their ground truth from ``gt_poses`` where
    ``meta`` says the dataset has it (none drawn otherwise), and the registered poses of each
    method of ``options["methods"]`` (one poses.csv each in ``poses``), with the intrinsics
    from ``cameras`` where the dataset gives them, else from the model."""
    with job_logging(log, step="view3d", dataset=options["dataset"]):
        info = read_meta(meta)
        table = read_split(split)
        queries = images_in(table, "query")
        rec = pycolmap.Reconstruction(str(model))
        train, intrinsics = model_cameras(rec, images_in(table, "train"))
        gt = {}
        if has_file(info, "gt_poses"):
            truth = read_gt_poses(gt_poses)
            gt = {n: truth[n] for n in queries if n in truth}
        offset = offset_of(info)
        est = registered_by_method(options["methods"], poses, offset)
        known = read_cameras(cameras) if has_file(info, "cameras") else None
        for name in sorted(set(gt).union(*est.values())):
            intrinsics[name] = query_camera(name, known, rec)
        cloud = read_point_cloud(Path(map))
        title = f"{info['name']}: map, train cameras, ground truth and estimates"
        fig = view_figure(
            points=cloud.points,
            colors=cloud.colors,
            train=train,
            gt=gt,
            estimates=est,
            frame_offset=offset,
            cameras=intrinsics,
            unit=units_of(info),
            title=title,
        )
        return write_view(view, fig, title=title)
