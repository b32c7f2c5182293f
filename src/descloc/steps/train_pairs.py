"""Rule ``train_pairs``: the Descriptor-Matcher's training pairs, by ζ-matching the map's 3D
keypoints with the train images' SIFT through the sparse model (paper eq. 4)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.data import images_in, read_split
from descloc.features3d.features import read_features3d
from descloc.matching.train_pairs import build_training_pairs, pairs_options, write_pairs
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    features: PathLike,
    model: PathLike,
    database: PathLike,
    split: PathLike,
    pairs: PathLike,
    report: PathLike,
    log: PathLike | None = None,
) -> dict[str, Any]:
    """``pairs`` (train/pairs.npz) and ``report`` (train/pairs.json, with the α and β the
    pairs were made with) from the 3D ``features``, the SfM ``model`` and ``database`` and
    the train images of ``split``. Options: ``dataset``, ``seed``, section ``train_pairs``."""
    with job_logging(log, step="train_pairs", dataset=options["dataset"]):
        arrays, out = build_training_pairs(
            features=read_features3d(Path(features)),
            model_dir=Path(model),
            database=Path(database),
            train=set(images_in(read_split(split), "train")),
            options=pairs_options(options, seed=int(options["seed"])),
        )
        out = {"features3d": str(features), **out}
        write_pairs(Path(pairs), Path(report), arrays, out)
    return out
