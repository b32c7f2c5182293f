"""Rule ``paper_table``: one of the paper's tables 1-7 (one dataset each) with our results
beside its numbers."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.evaluation.paper_report import write_paper_table
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    table_all: PathLike,
    out: list[PathLike],
    log: PathLike | None = None,
) -> list[Path]:
    """``out`` (table{n}.csv, .md and .tex, in one folder) of ``options["dataset"]`` from its
    ``table_all.csv``; ``options["recipe"]`` (the Descriptor-Matcher's recipe,
    :func:`~descloc.localization.methods.recipe`) goes in the caption."""
    with job_logging(log, step="paper_table", dataset=options["dataset"]):
        return write_paper_table(
            options["dataset"], Path(table_all), Path(out[0]).parent, options.get("recipe")
        )
