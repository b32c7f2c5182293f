"""Dataset formats: each module has ``read(root: Path) -> DatasetRecords``.

A reader finds the images, the official split (where the format has one), the ground-truth
poses converted to world-to-camera, and the intrinsics; the split policy, the frame stride
and the normalised layout are applied by :mod:`descloc.steps.ingest`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

from descloc.data import Camera, DatasetRecords, ImageRecord
from descloc.datasets.normalized import write_normalized

Reader = Callable[[Path], DatasetRecords]

# format name (as written in config/datasets.yaml) -> module under descloc.datasets
FORMATS: dict[str, str] = {
    "cambridge": "cambridge",  # Cambridge Landmarks (Shop Facade, Old Hospital, ...)
    "7scenes": "sevenscenes",  # Microsoft 7-Scenes (heads, fire, pumpkin, ...)
    "colmap": "colmap_model",  # a COLMAP model + images (South Building)
    "bundler": "bundler",  # Bundler bundle.out + list.txt (Photo Tourism Notre Dame)
    "strecha": "strecha",  # Strecha et al. 2008 (.camera files)
    "middlebury": "middlebury",  # Middlebury multi-view stereo (*_par.txt)
    "folder": "folder",  # a plain folder of images, no ground truth
    "photos": "photos",  # your photos (photos/, optional photos/queries/) and your scan
    "synthetic": "synthetic_scene",  # the embedded synthetic scene, rendered by this workflow
}

# Which formats define the train/query split themselves.
OFFICIAL_SPLIT_FORMATS = frozenset({"cambridge", "7scenes", "synthetic"})


def get_reader(fmt: str) -> Reader:
    """The ``read`` function of a format."""
    if fmt not in FORMATS:
        raise ValueError(f"Unknown dataset format: {fmt!r} (known: {', '.join(sorted(FORMATS))})")
    module = importlib.import_module(f"descloc.datasets.{FORMATS[fmt]}")
    reader: Reader = module.read
    return reader


__all__ = [
    "FORMATS",
    "OFFICIAL_SPLIT_FORMATS",
    "Camera",
    "DatasetRecords",
    "ImageRecord",
    "Reader",
    "get_reader",
    "write_normalized",
]
