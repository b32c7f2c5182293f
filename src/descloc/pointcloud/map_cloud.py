"""The map: ``map.ply`` from a fused MVS cloud (points that no train image made dropped, then
statistical outlier removal) or from a dataset's scanner cloud (outlier removal only)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from descloc.data import has_file, read_meta
from descloc.errors import InputError, MissingInputError
from descloc.mvs.fusion import read_fused_visibility
from descloc.pointcloud.filters import (
    keep_train_supported,
    median_spacing,
    statistical_outlier_removal,
)
from descloc.pointcloud.formats import read_point_cloud, write_ply

logger = logging.getLogger(__name__)


@dataclass(kw_only=True)
class MapOptions:
    """Options of :func:`build_map` (statistical outlier removal)."""

    sor_neighbors: int = 20  # k of the mean neighbour distance
    sor_std_ratio: float = 2.0  # drop points beyond mean + std_ratio * std


def build_map(
    *,
    cloud_path: Path,
    out: Path,
    options: MapOptions,
    vis_path: Path | None = None,
    images_path: Path | None = None,
    train: set[str] | None = None,
) -> dict[str, Any]:
    """``map.ply`` from a fused MVS cloud (dropping points no train image made, then SOR) or
    from a scanner's cloud (SOR only; pass no visibility). Writes ``out``, returns counts.

    A fused cloud comes with ``vis_path`` (``fused.ply.vis``) and ``images_path``
    (``fused.ply.images.txt``, the image names its indices refer to), both written by
    :func:`descloc.mvs.dense.reconstruct_dense` and read by
    :func:`descloc.mvs.fusion.read_fused_visibility`."""
    cloud = read_point_cloud(Path(cloud_path))
    report: dict[str, Any] = {"source": str(cloud_path), "input_points": len(cloud)}
    if (vis_path is None) != (images_path is None) or (vis_path is None) != (train is None):
        raise ValueError("build_map: give vis_path, images_path and train together, or none")
    if vis_path is not None and images_path is not None and train is not None:
        visibility = read_fused_visibility(Path(vis_path), Path(images_path))
        if len(visibility) != len(cloud):
            raise InputError(
                f"{vis_path} lists {len(visibility)} points but {cloud_path} holds {len(cloud)}"
            )
        cloud, keep = keep_train_supported(cloud, visibility, train)
        report["query_only_removed"] = int((~keep).sum())
    if len(cloud) < options.sor_neighbors + 1:
        raise InputError(
            f"map: only {len(cloud)} points left before outlier removal in {cloud_path}"
        )
    cloud, keep = statistical_outlier_removal(
        cloud, nb_neighbors=options.sor_neighbors, std_ratio=options.sor_std_ratio
    )
    report["sor_removed"] = int((~keep).sum())
    if len(cloud) == 0:
        raise InputError(f"map: the cloud from {cloud_path} is empty after outlier removal")
    report["points"] = len(cloud)
    report["median_spacing"] = median_spacing(cloud.points)
    report["bounding_box"] = [cloud.points.min(axis=0).tolist(), cloud.points.max(axis=0).tolist()]
    write_ply(Path(out), cloud)
    logger.info(
        "map: %d points (median spacing %.4g) -> %s", len(cloud), report["median_spacing"], out
    )
    return report


def scanner_cloud(meta_path: Path, scanner_path: Path) -> Path:
    """The normalised dataset's ``scanner.ply`` where its ``dataset.json`` says it has one;
    a clear error where it has none."""
    meta = read_meta(meta_path)
    if not has_file(meta, "scanner"):
        raise InputError(
            f"Dataset {meta.get('name')!r} has no scanner point cloud ({meta_path} says so); "
            "give one with `scanner:` in its entry, or use dense.map_source mvs"
        )
    if not Path(scanner_path).is_file():
        raise MissingInputError(f"No scanner point cloud at {scanner_path}")
    return Path(scanner_path)


def map_options(params: Mapping[str, Any]) -> MapOptions:
    """MapOptions from a dataset's validated ``params`` (section dense)."""
    d = params["dense"]
    return MapOptions(sor_neighbors=d["sor_neighbors"], sor_std_ratio=d["sor_std_ratio"])
