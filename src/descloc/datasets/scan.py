"""A dataset's scan, read and checked when it is ingested (not first by ``align_scan``, after
SfM and MVS): any supported format (:mod:`descloc.pointcloud.formats`, which refuses a file it
cannot read with one line naming it), points that are not finite dropped and counted
(organised PCD and E57 scans hold NaN, or flag points invalid, where the laser saw nothing),
and a scan that cannot be a map refused with one line naming the file: fewer than
:data:`MIN_SCAN_POINTS` points, or all at one place.

Units: the dataset's ``scan_units`` (:data:`SCAN_UNITS`) says what the scan's coordinates are
in, and the scan is scaled to metres. Without it the scan must be in metres: one whose LAS
header declares feet (GeoKey or WKT CRS, :func:`~descloc.pointcloud.survey.declared_units`)
or whose extent only millimetres explain (over :data:`MAX_EXTENT_M`) is refused, asking for
``scan_units``; given, ``scan_units`` is trusted over the file's declaration."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from descloc.errors import InputError
from descloc.pointcloud.formats import PointCloud, read_point_cloud_from
from descloc.pointcloud.survey import declared_units

logger = logging.getLogger(__name__)

# fewer points than this cannot be registered to (FPFH + RANSAC) nor serve as a map
MIN_SCAN_POINTS = 100

# the dataset key scan_units: metres per unit
SCAN_UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "ft": 0.3048,
    "us_ft": 1200.0 / 3937.0,
}
UNIT_NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres", "ft": "feet",
              "us_ft": "US survey feet"}  # fmt: skip

# Without scan_units, a scan whose robust extent (the diagonal of the box from the 1st to the
# 99th percentile on each axis, so that a few stray points do not count) exceeds this many
# units is taken for millimetres: no terrestrial scan of the photos' scene spans 5 km.
MAX_EXTENT_M = 5000.0
EXTENT_PERCENTILES = (1.0, 99.0)
EXTENT_SAMPLE = 200_000  # points the percentiles are taken over (evenly strided)


@dataclass(frozen=True)
class Scan:
    """A scan as ingested: its cloud (float64, in metres, the file's frame: ``cloud.points +
    origin``, with the origin kept apart where the file keeps it apart, as a LAS offset) and
    what reading it found."""

    cloud: PointCloud
    read: int  # points in the file
    dropped: int  # of those, not finite or flagged invalid (dropped)
    units: str = "m"  # what the file's coordinates are in (a SCAN_UNITS key)
    scale: float = 1.0  # metres per unit of the file: cloud = file's points x scale
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  # metres

    def points(self) -> np.ndarray:
        """The points in the file's frame, in metres (float64)."""
        return self.cloud.points + self.origin

    def local(self, offset: np.ndarray) -> np.ndarray:
        """The points less the frame ``offset``: ``cloud.points + (origin - offset)``, whose
        bracket is exact for a LAS offset and a frame offset in whole metres."""
        return self.cloud.points + (self.origin - np.asarray(offset, dtype=np.float64))


def robust_extent(points: np.ndarray) -> float:
    """The diagonal of the box from the 1st to the 99th percentile of ``points`` on each
    axis (over at most :data:`EXTENT_SAMPLE` of them, evenly strided)."""
    sample = points[:: max(1, len(points) // EXTENT_SAMPLE)]
    lo, hi = np.percentile(sample, EXTENT_PERCENTILES, axis=0)
    return float(np.linalg.norm(hi - lo))


def _check_units(path: Path, points: np.ndarray, units: str | None) -> tuple[str, float]:
    """The scan's units and metres per unit: ``units`` where given (trusted over what the
    file declares, with a warning where they differ), else metres, refused where the file
    declares other units or the extent says millimetres."""
    declared = declared_units(path)
    if units is not None:
        for d in declared:
            if d.unit != units:
                logger.warning(
                    "%s: %s declares %s; the dataset's scan_units %s is trusted", path, d.where,
                    UNIT_NAMES.get(d.unit, d.unit), units,
                )  # fmt: skip
        return units, SCAN_UNITS[units]
    for d in declared:
        if d.unit != "m":
            name = UNIT_NAMES.get(d.unit, d.unit)
            hint = d.unit if d.unit in SCAN_UNITS else "the unit it is in"
            raise InputError(
                f"{path}: {d.where} declares its coordinates in {name}, not metres; give the "
                f"dataset's scan_units ({hint})"
            )
    extent = robust_extent(points)
    if extent > MAX_EXTENT_M:
        raise InputError(
            f"{path}: the scan is probably in millimetres: its extent is {extent:,.0f} units "
            f"(1-99 % box diagonal), more than the {MAX_EXTENT_M:,.0f} m a scan in metres may "
            "span; give scan_units (mm, or m if it really spans that many metres)"
        )
    return "m", 1.0


def read_scan(path: Path, units: str | None = None) -> Scan:
    """The scan at ``path``, checked: readable, its non-finite and invalid points dropped
    (counted, with a warning), at least :data:`MIN_SCAN_POINTS` left, not all at one place,
    and scaled to metres from ``units`` (the dataset's ``scan_units``, a :data:`SCAN_UNITS`
    key; None: metres, checked as the module says). Anything else is an :class:`InputError`
    naming the file."""
    path = Path(path)
    if units is not None and units not in SCAN_UNITS:
        raise InputError(
            f"{path}: scan_units {units!r} is not a unit of length this project knows "
            f"(one of {', '.join(SCAN_UNITS)})"
        )
    try:
        cloud, origin = read_point_cloud_from(path, keep_invalid=True)
    except InputError:
        raise
    except (ValueError, OSError) as err:
        raise InputError(f"{path}: cannot read the scan ({err})") from None
    read = len(cloud)
    finite = np.isfinite(cloud.points).all(axis=1)
    dropped = int(read - finite.sum())
    if dropped:
        logger.warning(
            "%s: %d of %d points are not finite or flagged invalid (no return); dropped",
            path, dropped, read,
        )  # fmt: skip
        cloud = cloud.subset(finite)
    if len(cloud) < MIN_SCAN_POINTS:
        raise InputError(
            f"{path}: the scan has {len(cloud)} usable points, fewer than {MIN_SCAN_POINTS}"
            + (f" ({dropped} not finite)" if dropped else "")
        )
    if robust_extent(cloud.points) == 0.0:
        where = ", ".join(f"{v:.10g}" for v in np.median(cloud.points, axis=0) + origin)
        share = "all" if np.ptp(cloud.points, axis=0).max() == 0.0 else "most of"
        raise InputError(
            f"{path}: the scan has no extent: {share} its {len(cloud)} points are at one place "
            f"({where})"
        )
    units_used, scale = _check_units(path, cloud.points, units)
    if scale != 1.0:
        cloud, origin = PointCloud(cloud.points * scale, cloud.colors), origin * scale
        logger.info("%s: scan in %s, scaled to metres", path, UNIT_NAMES[units_used])
    return Scan(cloud=cloud, read=read, dropped=dropped, units=units_used, scale=scale,
                origin=origin)  # fmt: skip


__all__ = ["MAX_EXTENT_M", "MIN_SCAN_POINTS", "SCAN_UNITS", "Scan", "read_scan", "robust_extent"]
