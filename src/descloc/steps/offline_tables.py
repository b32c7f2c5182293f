"""Rule ``offline_tables``: one table of the datasets that run offline (the synthetic scene
and the local real scenes), both methods' medians and P90."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from descloc.evaluation.paper_report import write_offline_tables
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    tables: Sequence[PathLike],
    out: Sequence[PathLike],
    log: PathLike | None = None,
) -> list[Path]:
    """``out`` (offline.csv, .md and .tex in one folder)
    from the ``table_all.csv`` of each dataset of ``options["datasets"]``, in that order
    (a missing file: not run yet); ``options["recipes"]`` (dataset -> its Descriptor-Matcher
    recipe) go in the caption."""
    with job_logging(log, step="offline_tables", dataset="paper"):
        ours = dict(zip(options["datasets"], map(Path, tables), strict=True))
        return write_offline_tables(ours, Path(out[0]).parent, options.get("recipes"))
