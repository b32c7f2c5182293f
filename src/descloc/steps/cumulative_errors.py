"""Rule ``cumulative_errors``: the cumulative distribution of every method's position and
rotation errors (datasets with ground truth only: it plots ``errors.csv``)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from descloc.data import read_meta, units_of
from descloc.evaluation.error_plots import plot_cumulative_errors
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    errors: PathLike,
    meta: PathLike,
    cumulative: PathLike,
    log: PathLike | None = None,
) -> Path:
    """``cumulative`` from ``errors`` (errors.csv), in the unit of the dataset's ``meta``."""
    with job_logging(log, step="cumulative_errors", dataset=options["dataset"]):
        unit = units_of(read_meta(meta))
        return plot_cumulative_errors(pd.read_csv(errors), Path(cumulative), unit=unit)
