"""Evaluation (paper section 4.1, docs/evaluation.md): per-query position and rotation errors
against the ground truth, and the paper's percentile tables (nearest-rank percentiles over the
registered queries)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from descloc.errors import InputError
from descloc.localization.results import is_registered
from descloc.utils.geometry import Pose, rotation_error_deg

ERROR_COLUMNS = ["method", "image", "registered", "position_error", "rotation_error_deg"]
PERCENTILES = (25, 50, 75, 90, 95)
TABLE_COLUMNS = ["median", *(f"p{p}" for p in PERCENTILES)]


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
    where: str = "poses",
) -> pd.DataFrame:
    """One row per query: position error ||c_gt - c_est|| and rotation error in degrees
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
        rows.append(
            {
                "method": method,
                "image": name,
                "registered": registered,
                "position_error": pe,
                "rotation_error_deg": re,
            }
        )
    return pd.DataFrame(rows, columns=ERROR_COLUMNS)


def percentile_table(errors: pd.DataFrame, *, unit: str) -> pd.DataFrame:
    """The paper's table for one method: rows position and angle; median, p25..p95 over the
    registered queries; registered and queries counts; the unit of each row."""
    reg = errors[errors.registered.astype(bool)]
    out = []
    for row, col, u in (
        ("position", "position_error", unit),
        ("angle", "rotation_error_deg", "deg"),
    ):
        v = reg[col].to_numpy(dtype=np.float64)
        entry = {"error": row, "median": float(np.median(v)) if v.size else math.nan}
        entry.update({f"p{p}": nearest_rank(v, p) for p in PERCENTILES})
        entry.update({"registered": int(len(reg)), "queries": int(len(errors)), "unit": u})
        out.append(entry)
    return pd.DataFrame(out, columns=["error", *TABLE_COLUMNS, "registered", "queries", "unit"])


__all__ = [
    "ERROR_COLUMNS",
    "localization_errors",
    "nearest_rank",
    "percentile_table",
    "pose_errors",
]
