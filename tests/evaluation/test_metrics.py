"""Evaluation: errors per query (docs/evaluation.md, 180/pi erratum) and the paper's
nearest-rank percentile tables, recomputed independently here."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fixtures.dataset_files import dataset_inputs

from descloc.errors import InputError
from descloc.evaluation.metrics import (
    localization_errors,
    nearest_rank,
    percentile_table,
    run_evaluate,
)
from descloc.utils.geometry import Pose


def _rot(axis: np.ndarray, deg: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(deg)
    return np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * k @ k


def test_nearest_rank_is_the_papers_definition() -> None:
    v = np.array([5.0, 1.0, 4.0, 2.0, 3.0])
    # "P 25 % is the maximum error for 25 % of the data when sorted": ceil(0.25*5)=2 -> 2.0
    assert nearest_rank(v, 25) == 2.0
    assert nearest_rank(v, 50) == 3.0 and nearest_rank(v, 90) == 5.0 and nearest_rank(v, 95) == 5.0
    assert nearest_rank(np.arange(1, 101.0), 90) == 90.0  # not interpolated
    assert math.isnan(nearest_rank(np.array([]), 50))


def _poses_and_gt(n: int = 9, seed: int = 0):
    rng = np.random.default_rng(seed)
    gt, rows, expected = {}, [], {}
    for i in range(n):
        name = f"q{i}.jpg"
        R = _rot(rng.normal(size=3), rng.uniform(0, 90))
        c = rng.normal(size=3) * 5
        gt[name] = Pose.from_center(R, c)
        if i == 3:  # unregistered
            rows.append(
                {
                    "image": name,
                    "registered": False,
                    **dict.fromkeys("qw qx qy qz tx ty tz".split(), np.nan),
                }
            )
            continue
        dpos, drot = 0.01 * (i + 1), 0.1 * (i + 1)
        est = Pose.from_center(_rot(rng.normal(size=3), drot) @ R, c + dpos * np.array([0, 0, 1.0]))
        q, t = est.quat, est.t
        rows.append({"image": name, "registered": True, "qw": q[0], "qx": q[1], "qy": q[2],
                     "qz": q[3], "tx": t[0], "ty": t[1], "tz": t[2]})  # fmt: skip
        expected[name] = (dpos, drot)
    return pd.DataFrame(rows), gt, expected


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


def test_run_evaluate_writes_three_files(tmp_path: Path) -> None:
    poses, gt, _ = _poses_and_gt()
    ds = tmp_path / "dataset"
    ds.mkdir()
    pd.DataFrame({"image": sorted(gt), "split": "query"}).to_csv(ds / "split.csv", index=False)
    pd.DataFrame(
        [
            {
                "image": n,
                **dict(zip("qw qx qy qz".split(), p.quat, strict=True)),
                **dict(zip("tx ty tz".split(), p.t, strict=True)),
            }
            for n, p in gt.items()
        ]  # fmt: skip
    ).to_csv(ds / "gt_poses.csv", index=False)
    (ds / "dataset.json").write_text(json.dumps({"units": "m", "files": {"gt_poses": True}}))
    poses.to_csv(tmp_path / "a.csv", index=False)
    poses.assign(registered=False).to_csv(tmp_path / "b.csv", index=False)
    run_evaluate(
        **dataset_inputs(ds, "split", "gt_poses", "meta"),
        poses={"descriptor_matcher": tmp_path / "a.csv", "sfm_baseline": tmp_path / "b.csv"},
        errors_out=tmp_path / "errors.csv",
        table_out=tmp_path / "table.csv",
        table_all_out=tmp_path / "table_all.csv",
    )
    errors = pd.read_csv(tmp_path / "errors.csv")
    table = pd.read_csv(tmp_path / "table.csv")
    table_all = pd.read_csv(tmp_path / "table_all.csv")
    assert list(errors.columns) == [
        "method",
        "image",
        "registered",
        "position_error",
        "rotation_error_deg",
    ]
    assert set(table_all.method) == {"descriptor_matcher", "sfm_baseline"}
    assert "method" not in table.columns and table.registered.iloc[0] == 8
    assert (table_all[table_all.method == "sfm_baseline"].registered == 0).all()
    # table.csv recomputed from errors.csv, independently
    reg = errors[(errors.method == "descriptor_matcher") & errors.registered]
    v = np.sort(reg.position_error.to_numpy())
    for p in (25, 50, 75, 90, 95):
        assert table.loc[table.error == "position", f"p{p}"].iloc[0] == pytest.approx(
            v[int(np.ceil(p / 100 * v.size)) - 1]
        )


def _dataset(tmp_path: Path, gt: dict[str, Pose]) -> Path:
    ds = tmp_path / "dataset"
    ds.mkdir()
    pd.DataFrame({"image": sorted(gt), "split": "query"}).to_csv(ds / "split.csv", index=False)
    pd.DataFrame([{"image": n, **p.as_row()} for n, p in gt.items()]).to_csv(
        ds / "gt_poses.csv", index=False
    )
    (ds / "dataset.json").write_text(json.dumps({"units": "m", "files": {"gt_poses": True}}))
    return ds


def _evaluate(tmp_path: Path, ds: Path, poses: Path) -> None:
    run_evaluate(
        **dataset_inputs(ds, "split", "gt_poses", "meta"),
        poses={"descriptor_matcher": poses},
        errors_out=tmp_path / "errors.csv",
        table_out=tmp_path / "table.csv",
        table_all_out=tmp_path / "table_all.csv",
    )


@pytest.mark.parametrize("column,value", [("tx", np.inf), ("qw", np.nan)])
def test_non_finite_estimate_is_refused_naming_file_and_image(tmp_path, column, value) -> None:
    """Before: an inf translation gave an inf median in the table."""
    poses, gt, _ = _poses_and_gt()
    ds = _dataset(tmp_path, gt)
    poses.loc[poses.image == "q5.jpg", column] = value
    poses.to_csv(tmp_path / "poses.csv", index=False)
    with pytest.raises(InputError, match=r"poses\.csv: query 'q5\.jpg' .*non-finite"):
        _evaluate(tmp_path, ds, tmp_path / "poses.csv")
    assert not (tmp_path / "table.csv").exists() and not (tmp_path / "errors.csv").exists()


def test_non_finite_ground_truth_is_refused_naming_file_and_line(tmp_path) -> None:
    poses, gt, _ = _poses_and_gt()
    ds = _dataset(tmp_path, gt)
    table = pd.read_csv(ds / "gt_poses.csv")
    table.loc[4, "ty"] = np.nan  # line 6 of the file (header, then rows 0..)
    table.to_csv(ds / "gt_poses.csv", index=False)
    poses.to_csv(tmp_path / "poses.csv", index=False)
    where = re.escape(f"{ds / 'gt_poses.csv'}:6: image 'q4.jpg'")
    with pytest.raises(InputError, match=where):
        _evaluate(tmp_path, ds, tmp_path / "poses.csv")
    assert not (tmp_path / "table.csv").exists()


def test_registered_query_without_ground_truth_is_refused(tmp_path) -> None:
    poses, gt, _ = _poses_and_gt()
    ds = _dataset(tmp_path, gt)
    split = pd.read_csv(ds / "split.csv")
    pd.concat([split, pd.DataFrame({"image": ["q9.jpg"], "split": ["query"]})]).to_csv(
        ds / "split.csv", index=False
    )
    extra = poses.iloc[[0]].assign(image="q9.jpg")
    pd.concat([poses, extra]).to_csv(tmp_path / "poses.csv", index=False)
    with pytest.raises(InputError, match="no ground-truth pose for query 'q9.jpg'"):
        _evaluate(tmp_path, ds, tmp_path / "poses.csv")


def test_dataset_without_ground_truth_has_nothing_to_evaluate(tmp_path) -> None:
    poses, gt, _ = _poses_and_gt()
    ds = _dataset(tmp_path, gt)  # a gt_poses.csv the dataset says it does not have
    (ds / "dataset.json").write_text(json.dumps({"name": "f", "files": {"gt_poses": False}}))
    poses.to_csv(tmp_path / "poses.csv", index=False)
    with pytest.raises(InputError, match="has no ground truth"):
        _evaluate(tmp_path, ds, tmp_path / "poses.csv")
