"""Evaluation (paper section 4.1, SPEC.md section 4): per-query position and rotation errors
against the ground truth, and the paper's percentile tables (nearest-rank percentiles over the
registered queries)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from descloc.datasets.base import read_gt_poses, read_split
from descloc.geometry import Pose, rotation_error_deg
from descloc.io import write_csv
from descloc.localize import is_registered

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


def localization_errors(
    poses: pd.DataFrame, gt: Mapping[str, Pose], *, method: str, queries: list[str]
) -> pd.DataFrame:
    """One row per query: position error ||c_gt - c_est|| and rotation error in degrees
    (arccos((trace(R_gt R_est^T) - 1) / 2) * 180/pi); empty for an unregistered query. A query
    missing from ``poses`` counts as unregistered (never silently dropped)."""
    by_image = {r.image: r for r in poses.itertuples(index=False)}
    rows = []
    for name in queries:
        r = by_image.get(name)
        registered = r is not None and is_registered(r.registered)
        pe = re = math.nan
        if registered:
            if name not in gt:
                raise KeyError(f"No ground-truth pose for query {name!r}")
            est = Pose.from_quat_t([r.qw, r.qx, r.qy, r.qz], [r.tx, r.ty, r.tz])
            pe = float(np.linalg.norm(gt[name].center - est.center))
            re = rotation_error_deg(gt[name].R, est.R)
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


def run_evaluate(
    *,
    dataset_dir: Path,
    poses: Mapping[str, Path],
    errors_out: Path,
    table_out: Path,
    table_all_out: Path,
    main_method: str = "descriptor_matcher",
) -> pd.DataFrame:
    """errors.csv (every method), table.csv (the Descriptor-Matcher), table_all.csv."""
    dataset_dir = Path(dataset_dir)
    split = read_split(dataset_dir)
    queries = split.loc[split.split == "query", "image"].tolist()
    gt = read_gt_poses(dataset_dir)
    meta = json.loads((dataset_dir / "dataset.json").read_text())
    unit = str(meta.get("units", "model units"))
    frames, tables = [], []
    for method, path in poses.items():
        err = localization_errors(pd.read_csv(path), gt, method=method, queries=queries)
        frames.append(err)
        t = percentile_table(err, unit=unit)
        t.insert(0, "method", method)
        tables.append(t)
    errors = pd.concat(frames, ignore_index=True)
    table_all = pd.concat(tables, ignore_index=True)
    write_csv(errors_out, errors)
    write_csv(table_all_out, table_all)
    write_csv(table_out, table_all[table_all.method == main_method].drop(columns="method"))
    return table_all


__all__ = [
    "ERROR_COLUMNS",
    "localization_errors",
    "nearest_rank",
    "percentile_table",
    "run_evaluate",
]
