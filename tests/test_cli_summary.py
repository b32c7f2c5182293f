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


def _truncate(path: Path, keep: float = 0.6) -> None:
    """``path`` cut part way through (as a killed writer or a full disk leaves it)."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _garbage(path: Path) -> None:
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00garbage;;\xff\xfe,,\n\x01")


@pytest.mark.parametrize(
    ("what", "spoil"),
    [
        ("meta", lambda p: p.write_text('{"name": "scene", "units": "m", "cou')),
        ("meta", lambda p: p.write_text('{"name": "scene", "units": "m"}')),
        ("alignment", _truncate),
        ("alignment", lambda p: p.write_text('{"registered": 16, "images": 16}')),
        ("map_report", lambda p: p.write_text('{"points": "many", "median_spacing": "x"}')),
        ("table_all", _truncate),
        ("table_all", _garbage),
        ("table_all", lambda p: p.write_text(p.read_text().splitlines()[0] + "\n")),
        ("table_all", lambda p: pd.read_csv(p).drop(columns="unit").to_csv(p, index=False)),
        ("table", lambda p: (p.with_name("table_all.csv").unlink(), _garbage(p))),
        ("poses", _truncate),
        ("poses", _garbage),
        ("poses", lambda p: pd.read_csv(p).drop(columns="seconds").to_csv(p, index=False)),
        ("poses", lambda p: pd.read_csv(p).assign(seconds="slow").to_csv(p, index=False)),
    ],
    ids=["meta-cut", "meta-no-counts", "alignment-cut", "alignment-no-aligned", "map-strings",
         "table_all-cut", "table_all-garbage", "table_all-header-only", "table_all-no-unit",
         "table-garbage", "poses-cut", "poses-garbage", "poses-no-seconds", "poses-text"],
)  # fmt: skip
def test_summary_names_a_malformed_result_file_in_one_line(root: Path, what: str, spoil,
                                                           capsys) -> None:  # fmt: skip
    """A result file that is cut short, garbage or without what it should hold: one line
    naming it, exit status 2, no traceback; the other datasets are still summarised."""
    d = _results(root, "scene", "m")
    _results(root, "other", "m")
    path = d.poses("descriptor_matcher") if what == "poses" else getattr(d, what)
    spoil(path)
    assert cli.main(["summary", "--root", str(root), "scene", "other"]) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.splitlines()
    assert line.startswith(f"descloc summary: scene: {path}:"), line
    assert "Traceback" not in captured.err
    assert "other:   descriptor_matcher: 8/9 queries registered" in captured.out


def test_summary_refuses_a_misspelt_dataset_and_suggests_close_names(root: Path, capsys) -> None:
    _results(root, "scene", "m")
    assert cli.main(["summary", "--root", str(root), "synthtic", "scene", "sceen"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 2 and captured.out == ""
    assert lines[0].startswith("descloc summary: no dataset 'synthtic' ")
    assert "did you mean 'synthetic'" in lines[0], lines[0]
    assert lines[1].endswith("did you mean 'scene'?")  # a results folder's name counts too
    assert cli.main(["summary", "--root", str(root), "zzzzzz"]) == 2
    line = capsys.readouterr().err.strip()
    assert "no dataset 'zzzzzz'" in line and "configured: " in line and "\n" not in line
