"""Rule ``download``: one configured archive of a dataset, checked against its SHA-256."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.datasets.fetch import download
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(options: Mapping[str, Any], *, archive: PathLike, log: PathLike | None = None) -> Path:
    """Fetch ``options["url"]`` (HTTP(S) or file://) to ``archive``, refusing a body whose
    SHA-256 is not ``options["sha256"]``; nothing is left under ``archive`` on failure."""
    with job_logging(log, step="download", dataset=options["dataset"]):
        download(options["url"], Path(archive), sha256=options["sha256"])
    return Path(archive)
