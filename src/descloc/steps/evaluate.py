"""Rule ``evaluate``: per-query errors of every method against the ground truth, and the
percentile tables (docs/evaluation.md)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from descloc.data import has_file, images_in, read_gt_poses, read_meta, read_split, units_of
from descloc.errors import InputError
from descloc.evaluation.metrics import localization_errors, percentile_table, rounded_table
from descloc.localization import methods
from descloc.localization.results import read_local_poses
from descloc.utils.frame import offset_of
from descloc.utils.io import write_csv
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
MAIN_METHOD = methods.PAPER  # table.csv: the paper's method


def main(
    options: Mapping[str, Any],
    *,
    poses: Sequence[PathLike],
    split: PathLike,
    gt_poses: PathLike,
    meta: PathLike,
    errors: PathLike,
    table: PathLike,
    table_all: PathLike,
    log: PathLike | None = None,
) -> pd.DataFrame:
    """``errors`` (every method, every query, full precision, the position error's column
    named with the dataset's unit), ``table_all`` (percentiles per method, full precision:
    :mod:`descloc.evaluation.paper_report` reads it) and ``table`` (the Descriptor-Matcher's
    rows, its ``method`` first, rounded for reading: :func:`rounded_table`), from the
    dataset's ``split``, ``gt_poses`` and ``meta`` and one poses.csv per method of
    ``options["methods"]`` (in that order). Nothing non-finite enters a table: ground truth
    and registered poses are checked where they are read."""
    methods = list(options["methods"])
    if len(methods) != len(poses):
        raise ValueError(f"{len(poses)} poses files for the methods {methods}")
    with job_logging(log, step="evaluate", dataset=options["dataset"]):
        queries = images_in(read_split(split), "query")
        info = read_meta(meta)
        if not has_file(info, "gt_poses"):
            raise InputError(
                f"Dataset {info.get('name')!r} has no ground truth ({meta} says so): there is "
                "nothing to evaluate; the estimated poses are in localize/<method>/poses.csv"
            )
        gt = read_gt_poses(gt_poses)
        unit = units_of(info)
        frames, tables = [], []
        for method, path in zip(methods, poses, strict=True):
            err = localization_errors(
                read_local_poses(Path(path), offset_of(info)),
                gt,
                method=method,
                queries=queries,
                unit=unit,
                where=str(path),
            )
            frames.append(err)
            t = percentile_table(err, unit=unit)
            t.insert(0, "method", method)
            tables.append(t)
        every = pd.concat(tables, ignore_index=True)
        write_csv(errors, pd.concat(frames, ignore_index=True))
        write_csv(table_all, every)
        write_csv(table, rounded_table(every[every.method == MAIN_METHOD]))
    return every
