"""A dataset's scan, read and checked when it is ingested (not first by ``align_scan``, after
SfM and MVS): any supported format (:mod:`descloc.pointcloud.formats`), points that are not
finite dropped and counted (organised PCD and E57 scans hold NaN where the laser saw
nothing), and a scan that cannot be a map refused with one line naming the file."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from descloc.errors import InputError
from descloc.pointcloud.formats import PointCloud, read_point_cloud

logger = logging.getLogger(__name__)

# fewer points than this cannot be registered to (FPFH + RANSAC) nor serve as a map
MIN_SCAN_POINTS = 100


@dataclass(frozen=True)
class Scan:
    """A scan as ingested: its cloud (float64, the file's frame) and what reading it found."""

    cloud: PointCloud
    read: int  # points in the file
    dropped: int  # of those, not finite (dropped)


def read_scan(path: Path) -> Scan:
    """The scan at ``path``, checked: readable, its non-finite points dropped (counted, with a
    warning), at least :data:`MIN_SCAN_POINTS` left. Anything else is an :class:`InputError`
    naming the file."""
    path = Path(path)
    try:
        cloud = read_point_cloud(path)
    except (ValueError, OSError) as err:
        raise InputError(f"{path}: cannot read the scan ({err})") from None
    finite = np.isfinite(cloud.points).all(axis=1)
    dropped = int((~finite).sum())
    if dropped:
        logger.warning(
            "%s: %d of %d points are not finite (no return); dropped", path, dropped, len(cloud)
        )
        cloud = cloud.subset(finite)
    if len(cloud) < MIN_SCAN_POINTS:
        raise InputError(
            f"{path}: the scan has {len(cloud)} usable points, fewer than {MIN_SCAN_POINTS}"
            + (f" ({dropped} not finite)" if dropped else "")
        )
    return Scan(cloud=cloud, read=len(cloud) + dropped, dropped=dropped)


__all__ = ["MIN_SCAN_POINTS", "Scan", "read_scan"]
