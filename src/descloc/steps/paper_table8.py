"""Rule ``paper_table8``: the paper's table 8 (its comparison with published methods) with
our rows, for the datasets of ``paper_datasets``; the others are rendered "not run"."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from descloc.evaluation.paper_report import write_table8
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    tables: Sequence[PathLike],
    out: Sequence[PathLike],
    log: PathLike | None = None,
) -> list[Path]:
    """``out`` (table8.csv, .md and .tex in one folder) from the ``table_all.csv`` of each
    dataset of ``options["datasets"]``, in that order; table 8's other datasets: not run.
    ``options["recipes"]`` (dataset -> its Descriptor-Matcher recipe) go in the caption."""
    with job_logging(log, step="paper_table8", dataset="paper"):
        ours = dict(zip(options["datasets"], map(Path, tables), strict=True))
        return write_table8(ours, Path(out[0]).parent, options.get("recipes"))
