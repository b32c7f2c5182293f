"""Rule ``features3d``: 3D keypoints (3D SIFT or Harris 3D) and RIFT descriptors on the map."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pycolmap

from descloc.data import images_in, read_split
from descloc.features3d.features import compute_features3d, features3d_options, write_features3d
from descloc.features3d.footprint import footprint as sift_footprint
from descloc.features3d.neighbours import kdtree_workers
from descloc.pointcloud.formats import read_point_cloud
from descloc.utils.io import write_json
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    map: PathLike,  # noqa: A002  (the rule's input name)
    model: PathLike,
    split: PathLike,
    features: PathLike,
    report: PathLike,
    threads: int = 1,
    log: PathLike | None = None,
) -> dict[str, Any]:
    """``features`` (.npz: keypoints and descriptors) and ``report`` (.json) of the ``map``
    with detector ``options["detector"]`` and descriptor ``options["descriptor"]`` (the
    rule's wildcards) and the config section ``features3d``; with its ``units`` footprint
    the lengths follow the SIFT pixel footprint of the train photos of ``split`` in the SfM
    ``model`` (in the map's frame; SIFT at ``options["sparse"]["max_image_size"]``), which
    are not read otherwise. Its KD-tree queries run on ``threads`` threads (the results do
    not depend on it)."""
    with job_logging(log, step="features3d", dataset=options["dataset"]):
        opts = features3d_options(
            options, detector=options["detector"], descriptor=options["descriptor"]
        )
        seen, seen_report = None, None
        if opts.units == "footprint":
            seen, seen_report = sift_footprint(
                pycolmap.Reconstruction(str(model)),
                images_in(read_split(split), "train"),
                max_image_size=int(options["sparse"]["max_image_size"]),
            )
        with kdtree_workers(threads):
            computed = compute_features3d(read_point_cloud(Path(map)), opts, footprint=seen)
        write_features3d(Path(features), computed)
        out = {"map": str(map), **computed.meta, "footprint_report": seen_report}
        write_json(Path(report), out)
    return out
