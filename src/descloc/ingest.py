"""Ingestion, the first stage of the DAG: any supported format -> the normalised layout."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

from descloc.datasets import get_reader, write_normalized
from descloc.datasets.split import SplitOptions, assign_split
from descloc.errors import InputError, MissingInputError

logger = logging.getLogger(__name__)


def split_options(split: dict[str, Any], *, root: Path) -> SplitOptions:
    """SplitOptions from a validated ``split`` config block (query_list is relative to root)."""
    query_list = split.get("query_list")
    return SplitOptions(
        method=split["method"],
        fraction=float(split["fraction"]),
        step=int(split["step"]),
        offset=int(split["offset"]),
        query_list=(root / query_list) if query_list else None,
        stride={k: int(v) for k, v in split.get("stride", {}).items()},
    )


def ingest_dataset(
    *,
    name: str,
    fmt: str,
    root: str | os.PathLike[str],
    split: dict[str, Any],
    seed: int,
    out_dir: str | os.PathLike[str],
    link_images: bool = True,
    scanner: str | os.PathLike[str] | None = None,
) -> Path:
    """Read dataset ``name`` of format ``fmt`` at ``root``, split it, write ``out_dir``.

    ``scanner`` (relative to ``root``, or absolute) is a point cloud in the ground-truth frame
    (PLY, PCD, LAS/LAZ or E57) that becomes the dataset's ``scanner.ply``."""
    root = Path(root)
    if not root.is_dir():
        raise MissingInputError(f"Dataset {name!r}: no dataset folder at {root}")
    records = get_reader(fmt)(root)
    if scanner is not None:
        records.scanner = root / scanner
    records.images = assign_split(
        records.images, split_options(split, root=root), seed=seed, dataset=name
    )
    return write_normalized(out_dir, name=name, fmt=fmt, records=records, link=link_images)


def extract_downloads(
    archives: list[str | os.PathLike[str]], dest: str | os.PathLike[str], *, nested: bool
) -> Path:
    """Extract every downloaded archive of a dataset into one folder ``dest``."""
    import shutil

    from descloc.datasets.fetch import extract

    dest = Path(dest)
    staging = dest.parent / f".{dest.name}.staging"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    for i, archive in enumerate(archives):
        part = staging / f"part{i}"
        extract(Path(archive), part, nested=nested)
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
