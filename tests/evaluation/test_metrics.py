"""Evaluation: errors per query (docs/evaluation.md, 180/pi erratum) and the paper's
nearest-rank percentile tables, recomputed independently here."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fixtures.poses import poses_and_gt as _poses_and_gt

from descloc.evaluation.metrics import (
    localization_errors,
    nearest_rank,
    percentile_table,
)
from descloc.utils.geometry import Pose


def test_nearest_rank_is_the_papers_definition() -> None:
    v = np.array([5.0, 1.0, 4.0, 2.0, 3.0])
    # "P 25 % is the maximum error for 25 % of the data when sorted": ceil(0.25*5)=2 -> 2.0
    assert nearest_rank(v, 25) == 2.0
    assert nearest_rank(v, 50) == 3.0 and nearest_rank(v, 90) == 5.0 and nearest_rank(v, 95) == 5.0
    assert nearest_rank(np.arange(1, 101.0), 90) == 90.0  # not interpolated
    assert math.isnan(nearest_rank(np.array([]), 50))


def test_errors_and_table() -> None:
    poses, gt, expected = _poses_and_gt()
    queries = sorted(gt) + ["missing.jpg"]
    gt["missing.jpg"] = Pose.from_center(np.eye(3), np.zeros(3))
    err = localization_errors(poses, gt, method="m", queries=queries)
    assert len(err) == 10 and err.registered.sum() == 8  # q3 and the missing one
    for name, (dp, dr) in expected.items():
        row = err[err.image == name].iloc[0]
        assert row.position_error == pytest.approx(dp, abs=1e-9)
        assert row.rotation_error_deg == pytest.approx(dr, abs=1e-6)  # degrees, 180/pi
    assert err[~err.registered].position_error.isna().all()
    table = percentile_table(err, unit="m")
    pos = table[table.error == "position"].iloc[0]
    vals = sorted(d for d, _ in expected.values())
    assert pos.p25 == pytest.approx(vals[math.ceil(0.25 * 8) - 1]) and pos.p95 == pytest.approx(
        vals[-1]
    )
    assert pos["median"] == pytest.approx(np.median(vals))
    assert pos.registered == 8 and pos.queries == 10 and pos.unit == "m"
    assert table[table.error == "angle"].iloc[0].unit == "deg"
