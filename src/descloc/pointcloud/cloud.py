"""A point cloud in memory (:class:`PointCloud`) and what the readers of
:mod:`descloc.pointcloud.formats` and :mod:`descloc.pointcloud.survey` share: the one-line error
of a file that cannot be read, colours from any range, optional reader libraries."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from descloc.errors import InputError


@dataclass
class PointCloud:
    """A point cloud: (N, 3) float64 points and optional (N, 3) uint8 RGB colours."""

    points: np.ndarray
    colors: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Coerce points to float64 and check that colours match them in shape and range."""
        points = np.ascontiguousarray(self.points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {points.shape}")
        self.points = points
        if self.colors is not None:
            colors = np.asarray(self.colors)
            if colors.shape != points.shape:
                raise ValueError(
                    f"colors must have shape {points.shape} like the points, got {colors.shape}"
                )
            if colors.dtype != np.uint8:
                if not np.issubdtype(colors.dtype, np.integer):
                    raise TypeError(f"colors must be uint8 RGB, got dtype {colors.dtype}")
                if colors.size and (colors.min() < 0 or colors.max() > 255):
                    raise ValueError("colors must lie in 0..255")
            self.colors = np.ascontiguousarray(colors, dtype=np.uint8)

    def __len__(self) -> int:
        """Number of points."""
        return int(self.points.shape[0])

    def subset(self, mask_or_index: np.ndarray | Sequence[int] | Sequence[bool]) -> PointCloud:
        """The cloud restricted to a boolean mask (length N) or an integer index array."""
        sel = np.asarray(mask_or_index)
        if sel.dtype == np.bool_:
            if sel.shape != (len(self),):
                raise ValueError(f"boolean mask has shape {sel.shape}, expected ({len(self)},)")
        elif sel.size == 0:
            sel = sel.astype(np.intp)
        elif not np.issubdtype(sel.dtype, np.integer):
            raise TypeError(f"subset needs a boolean mask or integer indices, got {sel.dtype}")
        colors = None if self.colors is None else self.colors[sel]
        return PointCloud(self.points[sel], colors)


def unreadable(path: Path, reason: str) -> InputError:
    """The one-line error for a file that cannot be read: its name, its format, why."""
    fmt = path.suffix.lower().lstrip(".").upper()
    return InputError(f"{path}: cannot read this {fmt} file: {reason}")


def colors_to_uint8(values: np.ndarray) -> np.ndarray:
    """Map colour values to uint8: floats in [0, 1] or 8/16-bit integers (8-bit kept as is)."""
    values = np.asarray(values)
    if values.dtype == np.uint8:
        return values
    if values.size == 0:
        return values.astype(np.uint8)
    if np.issubdtype(values.dtype, np.floating):
        vmax = float(np.nanmax(values))
        scale = 255.0 if vmax <= 1.0 else (1.0 if vmax <= 255.0 else 255.0 / 65535.0)
        return np.clip(np.rint(np.nan_to_num(values) * scale), 0, 255).astype(np.uint8)
    if int(values.max()) <= 255:  # 8-bit values stored in a wider field (common in LAS)
        return np.clip(values, 0, 255).astype(np.uint8)
    return np.clip(np.rint(values.astype(np.float64) / 257.0), 0, 255).astype(np.uint8)


def grey_from_intensity(intensity: np.ndarray) -> np.ndarray:
    """Grey uint8 RGB from intensity: range [0,1], [0,255] or [0,65535], else scaled by the max."""
    values = np.nan_to_num(np.asarray(intensity, dtype=np.float64).reshape(-1))
    vmax = float(values.max()) if values.size else 0.0
    top = next((t for t in (1.0, 255.0, 65535.0) if vmax <= t), vmax)
    grey = np.clip(np.rint(values / top * 255.0), 0, 255).astype(np.uint8)
    return np.repeat(grey[:, None], 3, axis=1)


def import_optional(module: str, package: str, fmt: str) -> Any:
    """Import an optional reader module, or raise ImportError naming the package to install."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"reading {fmt} point clouds needs the '{package}' package: pip install {package}"
        ) from exc
