"""Rule ``sparse``: SfM over the train and query images (pycolmap), then alignment of the
model to the ground-truth frame (train camera centres only) where the dataset has one."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.data import has_file, images_in, read_cameras, read_gt_poses, read_meta, read_split
from descloc.sfm.align import align_to_ground_truth
from descloc.sfm.incremental import reconstruct_sparse, stage_options
from descloc.utils.io import write_json, write_model, write_text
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
    database: PathLike,
    unregistered: PathLike,
    alignment: PathLike,
    gt_poses: PathLike | None = None,
    threads: int = 1,
    log: PathLike | None = None,
) -> dict[str, Any]:
    """SfM of the normalised dataset: ``split`` (split.csv), ``cameras`` (cameras.csv, used
    where ``meta`` says the dataset has intrinsics), ``gt_poses`` (given, and used where
    ``meta`` says it has ground truth, only with ``align.method`` ground_truth: with method
    scan rule align_scan aligns the model and no ground truth is read) and the ``images``
    folder. Writes ``model`` (COLMAP binary folder),
    ``database`` (the features the model's tracks refer to), ``unregistered`` (one name per
    line) and ``alignment`` (the report, returned). Options: ``dataset``, ``seed`` and the
    config sections ``sparse``, ``align`` and ``deterministic``."""
    dataset = options["dataset"]
    with job_logging(log, step="sparse", dataset=dataset):
        opts = stage_options(options, seed=int(options["seed"]), threads=threads)
        model, database = Path(model), Path(database)
        table = read_split(split)
        names = table.image.tolist()
        train = set(images_in(table, "train"))
        info = read_meta(meta)
        known = read_cameras(cameras) if has_file(info, "cameras") else None
        if known is not None and set(known) != set(names):
            known = None  # partial intrinsics: let COLMAP estimate every camera alike
            logger.warning(
                "%s: cameras.csv does not cover every image; COLMAP estimates them", dataset
            )
        work = model.parent / "sfm"
        rec = reconstruct_sparse(
            Path(images),
            work,
            image_names=names,
            cameras=known,
            refine_intrinsics=opts.known_intrinsics == "refine",
            options=opts.sfm,
        )
        summary = _registration(rec, names, train, unregistered, dataset)
        if options["align"]["method"] == "scan":
            report = {
                "aligned": False,
                "reason": "align.method scan: rule align_scan registers the model to the "
                "scan (align/alignment.json); no ground truth is read",
                **summary,
            }
        elif has_file(info, "gt_poses"):
            if gt_poses is None:
                raise ValueError("align.method ground_truth needs gt_poses=")
            report = align_to_ground_truth(
                rec, read_gt_poses(gt_poses), train=train, options=opts.align
            )
            report = {"aligned": True, **summary, **report}
        else:
            report = {
                "aligned": False,
                "reason": "the dataset has no ground truth: COLMAP's frame "
                "and units ('model units') are kept",
                **summary,
            }
        write_model(rec, model)
        (work / "database.db").replace(database)  # same filesystem: an atomic move
        write_json(alignment, report)
    return report


def _registration(
    rec: Any, names: list[str], train: set[str], unregistered: PathLike, dataset: str
) -> dict[str, Any]:
    """What the SfM model ``rec`` registered of ``names``: the names it did not, one per line
    in ``unregistered``, logged, and the counts (the alignment report's first keys)."""
    registered = {im.name for im in rec.images.values() if im.has_pose}
    missing = [n for n in names if n not in registered]
    write_text(unregistered, "".join(f"{n}\n" for n in missing))
    n_train_reg = len(registered & train)
    logger.info(
        "%s: %d/%d images registered (%d/%d train); unregistered: %s",
        dataset,
        len(registered),
        len(names),
        n_train_reg,
        len(train),
        missing[:10] or "none",
    )
    return {
        "registered": len(registered),
        "images": len(names),
        "train_registered": n_train_reg,
        "query_registered": len(registered - train),
        "points3D": rec.num_points3D(),
        "mean_reprojection_error": rec.compute_mean_reprojection_error(),
    }
