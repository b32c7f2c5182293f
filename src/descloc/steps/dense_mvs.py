"""Rule ``dense_mvs``: multi-view stereo on the aligned sparse model (COLMAP's CUDA PatchMatch
or the CPU backend) and COLMAP's fusion into one coloured cloud, from the train images."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.data import images_in, read_split
from descloc.mvs.dense import dense_options, reconstruct_dense, write_report
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    model: PathLike,
    split: PathLike,
    images: PathLike,
    workspace: PathLike,
    fused: PathLike,
    vis: PathLike,
    fused_images: PathLike,
    report: PathLike,
    threads: int = 1,
    log: PathLike | None = None,
) -> dict[str, Any]:
    """``fused`` (PLY) with ``vis`` (its visibility, ``fused.ply.vis``) and ``fused_images``
    (the image names the visibility refers to), and ``report`` (mvs.json). ``workspace``
    keeps the undistorted images and depth maps between runs, stamped with what they were
    made from and rebuilt when that changes. Options: ``dataset`` and the config sections
    ``dense`` and ``deterministic``."""
    with job_logging(log, step="dense_mvs", dataset=options["dataset"]):
        for path, suffix in ((vis, ".vis"), (fused_images, ".images.txt")):
            if Path(path) != Path(f"{fused}{suffix}"):
                raise ValueError(f"COLMAP's fusion writes {fused}{suffix}, not {path}")
        out = reconstruct_dense(
            model_dir=Path(model),
            image_dir=Path(images),
            train=set(images_in(read_split(split), "train")),
            workspace=Path(workspace),
            fused=Path(fused),
            options=dense_options(options, threads=threads),
        )
        write_report(Path(report), out)
    return out
