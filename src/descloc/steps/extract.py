"""Rule ``extract``: a dataset's downloaded archives -> one folder ``resources/{dataset}/
extracted`` (safely: see :mod:`descloc.datasets.archives`)."""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from descloc.errors import InputError
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]
logger = logging.getLogger(__name__)


def main(
    options: Mapping[str, Any],
    *,
    archives: Sequence[PathLike],
    extracted: PathLike,
    log: PathLike | None = None,
) -> Path:
    """Extract every archive into ``extracted`` (options: ``dataset``, ``nested``: also
    extract archives found inside); two archives holding the same top-level name is an
    error. The folder appears whole or not at all."""
    from descloc.datasets.archives import extract

    with job_logging(log, step="extract", dataset=options["dataset"]):
        dest = Path(extracted)
        staging = dest.parent / f".{dest.name}.staging"
        if staging.exists():
            shutil.rmtree(staging)
        staging.mkdir(parents=True)
        for i, archive in enumerate(archives):
            part = staging / f"part{i}"
            extract(Path(archive), part, nested=bool(options["nested"]))
            for child in sorted(part.iterdir()):
                target = staging / "all" / child.name
                if target.exists():
                    raise InputError(f"Archives of {dest} both contain {child.name!r}")
                target.parent.mkdir(exist_ok=True)
                child.rename(target)
        if dest.exists():
            shutil.rmtree(dest)
        (staging / "all").mkdir(exist_ok=True)
        (staging / "all").rename(dest)
        shutil.rmtree(staging)
        logger.info("extracted %d archive(s) into %s", len(archives), dest)
    return dest
