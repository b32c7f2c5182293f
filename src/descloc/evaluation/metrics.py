"""Evaluation (paper section 4.1, docs/evaluation.md): per-query position and rotation errors
against the ground truth, and the paper's percentile tables (nearest-rank percentiles over the
registered queries)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np
import pandas as pd

from descloc.errors import InputError
from descloc.localization.results import is_registered
from descloc.utils.geometry import Pose, rotation_error_deg

#: The position units a dataset can be in (``dataset.json``'s ``units``) and the suffix each
#: gives the position-error column: metres, or COLMAP's arbitrary scale ("model units"), for
#: which a column named ``_m`` would be a lie.
POSITION_UNITS = {"m": "m", "model units": "model_units"}
PERCENTILES = (25, 50, 75, 90, 95)
TABLE_COLUMNS = ["median", *(f"p{p}" for p in PERCENTILES)]
COUNT_COLUMNS = ["registered", "queries"]
#: Significant figures of table.csv's error statistics (scale-free: right in model units too).
SIGNIFICANT_DIGITS = 3


def position_error_column(unit: str) -> str:
    """errors.csv's position-error column for a dataset in ``unit``: ``position_error_m``
    (metres) or ``position_error_model_units`` (COLMAP's arbitrary scale). The one place the
    name is made; every writer and reader of errors.csv takes it from here."""
    if unit not in POSITION_UNITS:
        raise ValueError(f"Unknown position unit {unit!r} (one of {sorted(POSITION_UNITS)})")
    return f"position_error_{POSITION_UNITS[unit]}"


def position_error_unit(columns: Iterable[str]) -> str:
    """The unit of an errors table from its column names (the inverse of
    :func:`position_error_column`), for a reader that has errors.csv but not its dataset's
    ``dataset.json``; a ValueError unless exactly one position-error column is there."""
    names = set(columns)
    found = [u for u in POSITION_UNITS if position_error_column(u) in names]
    if len(found) != 1:
        want = [position_error_column(u) for u in POSITION_UNITS]
        raise ValueError(f"An errors table needs exactly one of the columns {want}")
    return found[0]


def error_columns(unit: str) -> list[str]:
    """errors.csv's columns for a dataset in ``unit``."""
    return ["method", "image", "registered", position_error_column(unit), "rotation_error_deg"]


def round_significant(value: float, digits: int = SIGNIFICANT_DIGITS) -> float:
    """``value`` rounded to ``digits`` significant figures (0.00123456 -> 0.00123,
    123456 -> 123000; rounded from the float's exact binary value, an exact tie to even, as
    Python's ``format`` does); 0, NaN and infinities come back as they are."""
    if digits < 1:
        raise ValueError(f"digits must be at least 1, not {digits}")
    return float(f"{float(value):.{digits - 1}e}")


def rounded_table(table: pd.DataFrame, digits: int = SIGNIFICANT_DIGITS) -> pd.DataFrame:
    """A copy of a :func:`percentile_table` (with or without its ``method`` column) for
    reading: the error statistics to ``digits`` significant figures, the counts integers."""
    out = table.copy()
    out[TABLE_COLUMNS] = out[TABLE_COLUMNS].map(lambda v: round_significant(v, digits))
    out[COUNT_COLUMNS] = out[COUNT_COLUMNS].astype(np.int64)
    return out


def nearest_rank(values: np.ndarray, p: float) -> float:
    """The paper's percentile: the largest error among the smallest p % (nearest rank,
    not interpolated): sorted[ceil(p/100 * n) - 1]."""
    v = np.sort(np.asarray(values, dtype=np.float64))
    if v.size == 0:
        return math.nan
    k = max(1, math.ceil(p / 100.0 * v.size))
    return float(v[k - 1])


def pose_errors(gt: Pose, est: Pose) -> tuple[float, float]:
    """An estimate's position error ||c_gt - c_est|| (in the poses' units) and rotation error
    in degrees (:func:`descloc.utils.geometry.rotation_error_deg`)."""
    return float(np.linalg.norm(gt.center - est.center)), rotation_error_deg(gt.R, est.R)


def localization_errors(
    poses: pd.DataFrame,
    gt: Mapping[str, Pose],
    *,
    method: str,
    queries: list[str],
    unit: str,
    where: str = "poses",
) -> pd.DataFrame:
    """One row per query (errors.csv's :func:`error_columns`): position error
    ||c_gt - c_est|| in the dataset's ``unit`` and rotation error in degrees
    (arccos((trace(R_gt R_est^T) - 1) / 2) * 180/pi); empty for an unregistered query. A query
    missing from ``poses`` counts as unregistered (never silently dropped). A registered query
    without ground truth or with a non-finite pose is an InputError naming ``where`` (the
    poses file) and the image; the errors are finite by construction then."""
    by_image = {r.image: r for r in poses.itertuples(index=False)}
    rows = []
    for name in queries:
        r = by_image.get(name)
        registered = r is not None and is_registered(r.registered)
        pe = re = math.nan
        if registered:
            if name not in gt:
                raise InputError(f"{where}: no ground-truth pose for query {name!r}")
            values = np.array([r.qw, r.qx, r.qy, r.qz, r.tx, r.ty, r.tz], dtype=np.float64)
            if not np.isfinite(values).all():
                raise InputError(
                    f"{where}: query {name!r} ({method}) is registered with a non-finite pose"
                )
            pe, re = pose_errors(gt[name], Pose.from_quat_t(values[:4], values[4:]))
        rows.append([method, name, registered, pe, re])
    return pd.DataFrame(rows, columns=error_columns(unit))


def percentile_table(errors: pd.DataFrame, *, unit: str) -> pd.DataFrame:
    """The paper's table for one method: rows position and angle; median, p25..p95 over the
    registered queries; registered and queries counts; the unit of each row. ``errors`` has
    the position-error column of ``unit`` (:func:`position_error_column`)."""
    reg = errors[errors.registered.astype(bool)]
    out = []
    for row, col, u in (
        ("position", position_error_column(unit), unit),
        ("angle", "rotation_error_deg", "deg"),
    ):
        v = reg[col].to_numpy(dtype=np.float64)
        entry = {"error": row, "median": float(np.median(v)) if v.size else math.nan}
        entry.update({f"p{p}": nearest_rank(v, p) for p in PERCENTILES})
        entry.update({"registered": int(len(reg)), "queries": int(len(errors)), "unit": u})
        out.append(entry)
    return pd.DataFrame(out, columns=["error", *TABLE_COLUMNS, *COUNT_COLUMNS, "unit"])


__all__ = [
    "POSITION_UNITS",
    "SIGNIFICANT_DIGITS",
    "error_columns",
    "localization_errors",
    "nearest_rank",
    "percentile_table",
    "pose_errors",
    "position_error_column",
    "position_error_unit",
    "round_significant",
    "rounded_table",
]
