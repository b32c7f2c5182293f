"""``python -m descloc.cli summary``: where the results are, and their numbers, each with its
unit (metres or model units for positions and lengths, degrees for rotations, seconds)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from fixtures.poses import poses_and_gt

from descloc import cli
from descloc.evaluation.metrics import localization_errors, percentile_table
from descloc.paths import DatasetPaths

REPO = Path(__file__).resolve().parents[1]


def _results(root: Path, name: str, unit: str) -> DatasetPaths:
    """A dataset's results as the workflow writes them: dataset.json, the sparse alignment,
    the map report, table.csv and table_all.csv (from the poses fixture) and poses.csv."""
    d = DatasetPaths(name, base=root)
    d.meta.parent.mkdir(parents=True)
    d.meta.write_text(json.dumps({"name": name, "units": unit, "counts": {"train": 7, "query": 9},
                                  "files": {"gt_poses": True}}))  # fmt: skip
    d.alignment.parent.mkdir(parents=True)
    d.alignment.write_text(json.dumps({"registered": 16, "images": 16, "aligned": True,
                                       "train": {"position_median": 0.0012116973}}))  # fmt: skip
    d.map_report.parent.mkdir(parents=True)
    d.map_report.write_text(json.dumps({"points": 1234, "median_spacing": 0.02208428}))
    poses, gt, _ = poses_and_gt()
    err = localization_errors(poses, gt, method="descriptor_matcher", queries=sorted(gt), unit=unit)
    table = percentile_table(err, unit=unit)
    table.insert(0, "method", "descriptor_matcher")
    table.to_csv(d.table_all, index=False)
    table.to_csv(d.table, index=False)
    d.poses("descriptor_matcher").parent.mkdir(parents=True)
    poses.assign(seconds=[0.5, 1.0, 1.234567, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0][: len(poses)]).to_csv(
        d.poses("descriptor_matcher"), index=False
    )
    return d


@pytest.fixture()
def root(tmp_path: Path) -> Path:
    (tmp_path / "config").mkdir()
    shutil.copy(REPO / "config" / "datasets.yaml", tmp_path / "config" / "datasets.yaml")
    return tmp_path


@pytest.mark.parametrize("unit", ["m", "model units"])
def test_summary_prints_each_number_with_its_unit(root: Path, unit: str, capsys) -> None:
    d = _results(root, "scene", unit)
    assert cli.main(["summary", "--root", str(root), "scene"]) == 0
    out = capsys.readouterr().out
    table = pd.read_csv(d.table_all).set_index("error")
    pos, ang = table.loc["position"], table.loc["angle"]
    assert f"positions in {unit})" in out
    assert f"train centres 0.00121 {unit} median" in out
    assert f"(1234 points, median spacing 0.0221 {unit})" in out
    line = next(x for x in out.splitlines() if "descriptor_matcher:" in x)
    assert f"{int(pos.registered)}/{int(pos.queries)} queries registered" in line
    assert f"median {pos['median']:.3g} {unit}, {ang['median']:.3g} deg" in line
    assert f"/{pos.p95:.3g} {unit}, {ang.p25:.3g}/" in line and line.count(" deg") == 2
    # the median of the poses.csv times (to 3 significant figures), in seconds
    seconds = pd.read_csv(d.poses("descriptor_matcher")).seconds.median()
    assert line.endswith(f"; median {seconds:.3g} s per query")
    if unit != "m":  # model units are never called metres
        assert " m," not in line and " m;" not in line


def test_amount_rounds_and_names_the_unit() -> None:
    assert cli.amount(0.04575543377, "m") == "0.0458 m"
    assert cli.amount(0.2229065114, "deg") == "0.223 deg"
    assert cli.amount(123456.0, "model units") == "123000 model units"
    assert cli.amount(float("nan"), "m") == "n/a"


def test_summary_reads_a_table_without_a_method_column(root: Path, capsys) -> None:
    """A table.csv written before it named its method (and no table_all.csv)."""
    d = _results(root, "old", "m")
    d.table_all.unlink()
    pd.read_csv(d.table).drop(columns="method").to_csv(d.table, index=False)
    assert cli.main(["summary", "--root", str(root), "old"]) == 0
    assert "old:   descriptor_matcher: 8/9 queries registered; median " in capsys.readouterr().out
