"""The files of a normalised dataset folder as the keyword arguments the stages take."""

from __future__ import annotations

import json
from pathlib import Path


def dataset_inputs(d: Path, *keys: str) -> dict[str, Path]:
    """``split``, ``cameras``, ``gt_poses``, ``meta`` and ``images`` of dataset folder ``d``
    (only ``keys`` where given)."""
    files = {
        "split": d / "split.csv",
        "cameras": d / "cameras.csv",
        "gt_poses": d / "gt_poses.csv",
        "meta": d / "dataset.json",
        "images": d / "images",
    }
    return {k: files[k] for k in keys} if keys else files


def set_files(d: Path, **flags: bool) -> None:
    """Edit ``dataset.json``'s ``files`` entry (what the dataset holds) in place."""
    meta = json.loads((d / "dataset.json").read_text())
    meta["files"].update(flags)
    (d / "dataset.json").write_text(json.dumps(meta))
