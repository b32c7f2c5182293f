"""Rule evaluate: errors.csv, table.csv and table_all.csv from each method's poses and the
dataset's ground truth; non-finite numbers and missing ground truth refused where they enter."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fixtures.dataset_files import dataset_inputs
from fixtures.poses import poses_and_gt as _poses_and_gt

from descloc.errors import InputError
from descloc.steps import evaluate
from descloc.utils.geometry import Pose


def test_evaluate_writes_three_files(tmp_path: Path) -> None:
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
    evaluate.main(
        {"dataset": "test", "methods": ["descriptor_matcher", "sfm_baseline"]},
        **dataset_inputs(ds, "split", "gt_poses", "meta"),
        poses=[tmp_path / "a.csv", tmp_path / "b.csv"],
        errors=tmp_path / "errors.csv",
        table=tmp_path / "table.csv",
        table_all=tmp_path / "table_all.csv",
    )
    errors = pd.read_csv(tmp_path / "errors.csv")
    table = pd.read_csv(tmp_path / "table.csv")
    table_all = pd.read_csv(tmp_path / "table_all.csv")
    assert list(errors.columns) == [
        "method",
        "image",
        "registered",
        "position_error_m",
        "rotation_error_deg",
    ]
    assert set(table_all.method) == {"descriptor_matcher", "sfm_baseline"}
    assert table.columns[0] == "method" and set(table.method) == {"descriptor_matcher"}
    assert list(table.columns[1:]) == [c for c in table_all.columns if c != "method"]
    assert table.registered.iloc[0] == 8
    assert (table_all[table_all.method == "sfm_baseline"].registered == 0).all()
    # table.csv and table_all.csv recomputed from errors.csv, independently: table_all at
    # full precision, table.csv to 3 significant figures, its counts integers
    reg = errors[(errors.method == "descriptor_matcher") & errors.registered]
    v = np.sort(reg.position_error_m.to_numpy())
    dm = table_all[table_all.method == "descriptor_matcher"]
    for p in (25, 50, 75, 90, 95):
        want = v[int(np.ceil(p / 100 * v.size)) - 1]
        assert dm.loc[dm.error == "position", f"p{p}"].iloc[0] == pytest.approx(want, rel=1e-9)
        got = table.loc[table.error == "position", f"p{p}"].iloc[0]
        assert got == float(f"{want:.2e}") and got == pytest.approx(want, rel=5e-3)
    text = (tmp_path / "table.csv").read_text().splitlines()
    assert text[0] == "method,error,median,p25,p50,p75,p90,p95,registered,queries,unit"
    for line in text[1:]:  # at most 3 significant figures; counts without a decimal point
        cells = line.split(",")
        assert all(len(c.lstrip("0.-").replace(".", "")) <= 3 for c in cells[2:8]), line
        assert cells[8:10] == ["8", "9"], line


def test_evaluate_names_the_position_column_in_model_units(tmp_path: Path) -> None:
    """A dataset in COLMAP's arbitrary scale: errors.csv's column says model units, not
    metres, and the tables' position rows carry that unit."""
    poses, gt, _ = _poses_and_gt()
    ds = _dataset(tmp_path, gt, units="model units")
    poses.to_csv(tmp_path / "poses.csv", index=False)
    _evaluate(tmp_path, ds, tmp_path / "poses.csv")
    errors = pd.read_csv(tmp_path / "errors.csv")
    assert list(errors.columns) == [
        "method", "image", "registered", "position_error_model_units", "rotation_error_deg"
    ]  # fmt: skip
    table = pd.read_csv(tmp_path / "table.csv").set_index("error")
    assert table.loc["position", "unit"] == "model units" and table.method.iloc[0] == (
        "descriptor_matcher"
    )
    reg = errors[errors.registered]
    assert table.loc["position", "median"] == pytest.approx(
        reg.position_error_model_units.median(), rel=5e-3
    )


def _dataset(tmp_path: Path, gt: dict[str, Pose], units: str = "m") -> Path:
    ds = tmp_path / "dataset"
    ds.mkdir()
    pd.DataFrame({"image": sorted(gt), "split": "query"}).to_csv(ds / "split.csv", index=False)
    pd.DataFrame([{"image": n, **p.as_row()} for n, p in gt.items()]).to_csv(
        ds / "gt_poses.csv", index=False
    )
    (ds / "dataset.json").write_text(json.dumps({"units": units, "files": {"gt_poses": True}}))
    return ds


def _evaluate(tmp_path: Path, ds: Path, poses: Path) -> None:
    evaluate.main(
        {"dataset": "test", "methods": ["descriptor_matcher"]},
        **dataset_inputs(ds, "split", "gt_poses", "meta"),
        poses=[poses],
        errors=tmp_path / "errors.csv",
        table=tmp_path / "table.csv",
        table_all=tmp_path / "table_all.csv",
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
