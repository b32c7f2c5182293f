"""Evaluation: errors per query (docs/evaluation.md, 180/pi erratum) and the paper's
nearest-rank percentile tables, recomputed independently here."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from fixtures.poses import poses_and_gt as _poses_and_gt

from descloc.evaluation.metrics import (
    error_columns,
    localization_errors,
    nearest_rank,
    percentile_table,
    position_error_column,
    position_error_unit,
    round_significant,
    rounded_table,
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
    err = localization_errors(poses, gt, method="m", queries=queries, unit="m")
    assert list(err.columns) == error_columns("m")
    assert len(err) == 10 and err.registered.sum() == 8  # q3 and the missing one
    for name, (dp, dr) in expected.items():
        row = err[err.image == name].iloc[0]
        assert row.position_error_m == pytest.approx(dp, abs=1e-9)
        assert row.rotation_error_deg == pytest.approx(dr, abs=1e-6)  # degrees, 180/pi
    assert err[~err.registered].position_error_m.isna().all()
    table = percentile_table(err, unit="m")
    pos = table[table.error == "position"].iloc[0]
    vals = sorted(d for d, _ in expected.values())
    assert pos.p25 == pytest.approx(vals[math.ceil(0.25 * 8) - 1]) and pos.p95 == pytest.approx(
        vals[-1]
    )
    assert pos["median"] == pytest.approx(np.median(vals))
    assert pos.registered == 8 and pos.queries == 10 and pos.unit == "m"
    assert table[table.error == "angle"].iloc[0].unit == "deg"


def test_the_position_error_column_states_the_unit() -> None:
    """Metres say _m; COLMAP's arbitrary scale says model units (a column named _m would be
    a lie there); an unknown unit is refused rather than given a made-up name."""
    assert position_error_column("m") == "position_error_m"
    assert position_error_column("model units") == "position_error_model_units"
    assert error_columns("model units") == [
        "method", "image", "registered", "position_error_model_units", "rotation_error_deg"
    ]  # fmt: skip
    with pytest.raises(ValueError, match="Unknown position unit 'cm'"):
        position_error_column("cm")
    for unit in ("m", "model units"):  # and back, from a table's columns
        assert position_error_unit(error_columns(unit)) == unit
    with pytest.raises(ValueError, match="exactly one"):
        position_error_unit(["method", "position_error", "rotation_error_deg"])
    with pytest.raises(ValueError, match="exactly one"):
        position_error_unit(["position_error_m", "position_error_model_units"])


def test_a_model_units_dataset_gets_its_column_and_table() -> None:
    poses, gt, expected = _poses_and_gt()
    err = localization_errors(poses, gt, method="m", queries=sorted(gt), unit="model units")
    assert "position_error_m" not in err.columns
    q = sorted(expected)[0]
    assert err.set_index("image").position_error_model_units[q] == pytest.approx(expected[q][0])
    table = percentile_table(err, unit="model units").set_index("error")
    assert table.unit.to_dict() == {"position": "model units", "angle": "deg"}


@pytest.mark.parametrize(
    "value,want",
    [
        (0.00123456, 0.00123),
        (0.04575543377, 0.0458),
        (0.2229065114, 0.223),
        (0.1020529595, 0.102),
        (1.0, 1.0),
        (9.9951, 10.0),  # rounds up into the next decade
        (123456.0, 123000.0),
        (-0.0012349, -0.00123),
        (1.23456e-12, 1.23e-12),
        (0.0, 0.0),
        (math.inf, math.inf),
    ],
)
def test_round_significant_keeps_three_figures(value: float, want: float) -> None:
    assert round_significant(value) == want
    assert f"{round_significant(value):.10g}" == f"{want:.10g}"  # as write_csv prints it


def test_round_significant_of_nan_and_other_digits() -> None:
    assert math.isnan(round_significant(math.nan))
    assert round_significant(0.123456, 1) == 0.1 and round_significant(0.123456, 5) == 0.12346
    assert round_significant(np.float64(2.71828)) == 2.72
    with pytest.raises(ValueError, match="at least 1"):
        round_significant(1.0, 0)


def test_rounded_table_rounds_the_statistics_and_keeps_counts_integers() -> None:
    table = pd.DataFrame(
        {"method": ["dm", "dm"], "error": ["position", "angle"],
         "median": [0.04575543377, 0.2229065114], "p25": [0.00123456, np.nan],
         "p50": [0.0425, 0.213], "p75": [0.06039544496, 0.381991596],
         "p90": [0.1008228446, 0.6088749635], "p95": [0.1020529595, 0.7018440239],
         "registered": [18.0, 18.0], "queries": [18, 18], "unit": ["m", "deg"]}
    )  # fmt: skip
    out = rounded_table(table)
    assert list(out.columns) == list(table.columns)
    assert out["median"].tolist() == [0.0458, 0.223]
    assert out.p25[0] == 0.00123 and math.isnan(out.p25[1])
    assert out.p95.tolist() == [0.102, 0.702]
    assert out.registered.dtype == np.int64 and out.queries.tolist() == [18, 18]
    assert table["median"][0] == 0.04575543377  # the input is left as it is
