"""Rule ``train_matcher``: the Random Forest Descriptor-Matcher on the training pairs, with its
shortlist and the validation report."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from descloc.features3d.features import read_features3d
from descloc.matching.matcher import matcher_options, save_matcher
from descloc.matching.train_pairs import read_pairs, read_pairs_report
from descloc.matching.training import train_matcher
from descloc.utils.io import write_json
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    features: PathLike,
    pairs: PathLike,
    pairs_report: PathLike,
    matcher: PathLike,
    validation: PathLike,
    threads: int = 1,
    log: PathLike | None = None,
) -> dict[str, Any]:
    """``matcher`` (model/matcher.joblib) and ``validation`` (model/validation.json) from the
    3D ``features``, the training ``pairs`` and their report (``pairs.json``: the α and β
    the pairs were made with, which the hard negatives must respect; no default stands in
    for them). Options: ``dataset``, ``seed``, section ``matcher``."""
    with job_logging(log, step="train_matcher", dataset=options["dataset"]):
        f = read_features3d(Path(features))
        info = read_pairs_report(Path(pairs_report))
        trained, out = train_matcher(
            desc3d=f.descriptors,
            pairs=read_pairs(Path(pairs)),
            options=matcher_options(options, seed=int(options["seed"]), threads=threads),
            points3D=f.points3D.astype(np.float64),
            alpha=info["alpha"],
            beta=info["beta"],
        )
        save_matcher(Path(matcher), trained)
        write_json(Path(validation), {"features3d": str(features), **out, "meta": trained.meta})
    return out
