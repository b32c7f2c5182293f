"""Rule ``localization_figure``: the paper's figure 1 for a few queries: the photo beside the
map rendered from the Descriptor-Matcher's pose, with its inlier matches, and the map rendered
from the refined pose where the refinement is switched on. A dataset without ground truth
(``dataset.json`` ``files.gt_poses`` false) has no errors.csv: its captions carry no errors."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pycolmap
from PIL import Image

from descloc.data import has_file, read_cameras, read_meta, units_of
from descloc.errors import InputError
from descloc.evaluation.error_plots import registered_poses
from descloc.evaluation.metrics import position_error_column
from descloc.evaluation.query_figure import localization_figure, render_points
from descloc.localization import methods
from descloc.localization.localizers import query_camera
from descloc.localization.results import is_registered, read_inliers
from descloc.pointcloud.formats import read_point_cloud
from descloc.utils.frame import offset_of
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
METHOD = methods.PAPER  # the figure shows the paper's method, and its refinement


def _error_text(error: tuple[float, float] | None, unit: str) -> str:
    return "" if error is None else f" (error {error[0]:.3g} {unit}, {error[1]:.2f} deg)"


def main(
    options: Mapping[str, Any],
    *,
    map: PathLike,  # noqa: A002  (the rule's input name)
    poses: PathLike,
    inliers: Sequence[PathLike],
    cameras: PathLike,
    images: PathLike,
    meta: PathLike,
    model: PathLike,
    figure: PathLike,
    errors: PathLike | None = None,
    refined: PathLike | None = None,
    log: PathLike | None = None,
) -> list[dict[str, Any]]:
    """The first ``options["max_queries"]`` registered queries of the
    Descriptor-Matcher (by name) that have inlier matches, each captioned with its errors
    from ``errors`` (errors.csv: required where ``meta`` says the dataset has ground truth;
    not read where it has none, and then no caption carries errors); with ``refined`` (the
    refined method's poses.csv) a third column renders the map from the refined pose,
    captioned with its errors or that it was rejected.
    Intrinsics from ``cameras`` where ``meta`` says the dataset has them, else from the SfM
    ``model``. Returns the rows drawn (name, image, render, points2D, projected, caption,
    and with ``refined`` render_refined, caption_refined)."""
    with job_logging(log, step="localization_figure", dataset=options["dataset"]):
        info = read_meta(meta)
        cloud = read_point_cloud(Path(map))
        colors = cloud.colors
        if colors is None:
            colors = np.full((len(cloud), 3), 90, np.uint8)
        estimated = registered_poses(Path(poses), offset_of(info))
        matches = read_inliers([Path(p) for p in inliers])
        unit = units_of(info)
        errs: dict[tuple[str, str], tuple[float, float]] = {}  # no ground truth: no errors
        if has_file(info, "gt_poses"):
            if errors is None:
                raise InputError(
                    f"localization_figure: {meta} says the dataset has ground truth: give errors"
                )
            e = pd.read_csv(errors, dtype={"image": str})
            e = e[e.registered.map(is_registered).astype(bool)]
            columns = ["method", "image", position_error_column(unit), "rotation_error_deg"]
            errs = {(m, n): (pe, re) for m, n, pe, re in e[columns].itertuples(index=False)}
        cams = read_cameras(cameras) if has_file(info, "cameras") else None
        sfm = None if cams is not None else pycolmap.Reconstruction(str(model))
        better = registered_poses(Path(refined), offset_of(info)) if refined is not None else None
        items = []
        chosen = sorted(set(estimated) & set(matches))[: int(options["max_queries"])]
        for name in chosen:
            camera = query_camera(name, cams, sfm)
            pose = estimated[name]
            p2d, p3d = matches[name]
            pc = (pose.R @ p3d.T).T + pose.t
            img = np.asarray(Image.open(Path(images) / name).convert("RGB"))
            item = {
                "name": name,
                "image": img,
                "render": render_points(cloud.points, colors, pose, camera),
                "points2D": np.asarray(p2d, dtype=np.float64),
                "projected": camera.img_from_cam(pc),
                "caption": "map rendered from the estimated pose"
                + _error_text(errs.get((METHOD, name)), unit),
            }
            if better is not None:
                if name in better:
                    item["render_refined"] = render_points(
                        cloud.points, colors, better[name], camera
                    )
                    item["caption_refined"] = "... from the refined pose" + _error_text(
                        errs.get((methods.REFINED, name)), unit
                    )
                else:
                    item["render_refined"] = np.full_like(item["render"], 255)
                    item["caption_refined"] = "refinement: rejected (unregistered)"
            items.append(item)
        localization_figure(items, Path(figure), title=f"Descriptor-Matcher: {info['name']}")
    return items
