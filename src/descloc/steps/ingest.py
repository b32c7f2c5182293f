"""Rule ``ingest``: any supported dataset format -> the normalised layout of
``results/{dataset}/dataset/`` (see :mod:`descloc.data`)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.data import LAYOUT
from descloc.datasets import get_reader, write_normalized
from descloc.datasets.split import SplitOptions, assign_split
from descloc.errors import MissingInputError
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def _split_options(split: Mapping[str, Any], *, root: Path) -> SplitOptions:
    query_list = split.get("query_list")
    return SplitOptions(
        method=split["method"],
        fraction=float(split["fraction"]),
        step=int(split["step"]),
        offset=int(split["offset"]),
        query_list=(root / query_list) if query_list else None,
        stride={k: int(v) for k, v in split.get("stride", {}).items()},
    )


def main(
    options: Mapping[str, Any],
    *,
    source: PathLike,
    root: PathLike,
    split: PathLike,
    cameras: PathLike,
    gt_poses: PathLike,
    scanner: PathLike,
    images: PathLike,
    meta: PathLike,
    log: PathLike | None = None,
) -> Path:
    """Read the dataset at ``root``, a folder inside the rule's input ``source``, split it and
    write the six outputs (one folder); returns ``meta``. Options: ``dataset``, ``format``,
    ``split`` (the config block), ``seed``, ``link_images``, ``scanner`` (a cloud relative to
    ``root``, or None), ``scan_units`` (what the scan is in, or None: metres)."""
    name = options["dataset"]
    with job_logging(log, step="ingest", dataset=name):
        outputs = {
            "split": split,
            "cameras": cameras,
            "gt_poses": gt_poses,
            "scanner": scanner,
            "images": images,
            "meta": meta,
        }
        out_dir = Path(meta).parent
        for key, path in outputs.items():
            if Path(path) != out_dir / LAYOUT[key]:
                raise ValueError(f"ingest writes {key} as {out_dir / LAYOUT[key]}, not {path}")
        root = Path(root)
        if not root.resolve().is_relative_to(Path(source).resolve()):
            raise ValueError(f"the dataset folder {root} is not inside the input {source}")
        if not root.is_dir():
            raise MissingInputError(f"Dataset {name!r}: no dataset folder at {root}")
        reader: Any = get_reader(options["format"])
        if "fov_deg" in options:  # format photos: its cameras' field-of-view bounds, and
            # `scanner:` choosing among its scan.* files
            from descloc.localization.intrinsics import FovBounds

            fov = FovBounds(*map(float, options["fov_deg"]))
            records = reader(root, fov_bounds=fov, scanner=options.get("scanner"))
        else:
            records = reader(root)
        if options.get("scanner") is not None:
            records.scanner = root / options["scanner"]
        records.scan_units = options.get("scan_units")
        records.images = assign_split(
            records.images,
            _split_options(options["split"], root=root),
            seed=int(options["seed"]),
            dataset=name,
        )
        write_normalized(
            out_dir,
            name=name,
            fmt=options["format"],
            records=records,
            link=bool(options.get("link_images", True)),
        )
    return Path(meta)
