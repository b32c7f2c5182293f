"""The workflow's own outputs, where a run has written them: every results/*/table.csv must
be the nearest-rank percentiles of its errors.csv, recomputed here independently (and rounded
to table.csv's significant figures). CI runs the reduced synthetic scene end to end first
(config/ci.yaml), then this test."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from descloc.evaluation.metrics import position_error_column, round_significant

REPO = Path(__file__).resolve().parents[2]
TABLES = sorted((REPO / "results").glob("*/table.csv"))


@pytest.mark.skipif(not TABLES, reason="no results/*/table.csv: run the workflow first")
@pytest.mark.parametrize("table_path", TABLES, ids=[p.parent.name for p in TABLES])
def test_table_is_recomputed_from_errors(table_path: Path) -> None:
    writers = [REPO / "src/descloc/steps/evaluate.py", REPO / "src/descloc/evaluation/metrics.py"]
    if table_path.stat().st_mtime < max(w.stat().st_mtime for w in writers):
        why = f"{table_path} is older than the code that writes it: re-run the workflow"
        print(why)
        pytest.skip(why)
    errors = pd.read_csv(table_path.parent / "errors.csv")
    dm = errors[errors.method == "descriptor_matcher"]
    assert len(dm) > 0
    table = pd.read_csv(table_path).set_index("error")
    assert (table.method == "descriptor_matcher").all()
    reg = dm[dm.registered.astype(str).str.lower() == "true"]
    position = position_error_column(table.loc["position", "unit"])
    for row, col in (("position", position), ("angle", "rotation_error_deg")):
        v = sorted(float(x) for x in reg[col])
        assert table.loc[row, "registered"] == len(v) and table.loc[row, "queries"] == len(dm)
        if not v:
            continue
        n = len(v)
        mid = (v[(n - 1) // 2] + v[n // 2]) / 2
        assert table.loc[row, "median"] == pytest.approx(round_significant(mid), rel=1e-12)
        for p in (25, 50, 75, 90, 95):
            want = round_significant(v[max(1, math.ceil(p * n / 100)) - 1])
            assert table.loc[row, f"p{p}"] == pytest.approx(want, rel=1e-12), (row, p)
    assert np.isfinite(table.loc["position", "median"]) or len(reg) == 0


REFINED = sorted((REPO / "results").glob("*/localize/descriptor_matcher_refined/poses.csv"))


@pytest.mark.skipif(not REFINED, reason="no refined poses in results/: run the workflow first")
@pytest.mark.parametrize("path", REFINED, ids=[p.parents[2].name for p in REFINED])
def test_refined_poses_extend_the_descriptor_matchers(path: Path) -> None:
    """The refined method reuses the Descriptor-Matcher's output: the same queries, registered
    only where the Descriptor-Matcher registered them, each taking longer by the refinement;
    its rows in table_all.csv count what its poses.csv registered (a dataset without ground
    truth, e.g. a folder of photos, has no table)."""
    refined = pd.read_csv(path, dtype={"image": str}).set_index("image")
    dm = pd.read_csv(path.parents[1] / "descriptor_matcher" / "poses.csv", dtype={"image": str})
    dm = dm.set_index("image")
    assert sorted(refined.index) == sorted(dm.index)
    reg = refined.registered.astype(str).str.lower() == "true"
    dm_reg = dm.registered.astype(str).str.lower() == "true"
    assert not (reg & ~dm_reg.reindex(refined.index)).any()
    longer = refined.seconds[reg] > dm.seconds.reindex(refined.index)[reg]
    assert longer.all()
    results = path.parents[2]
    if not (results / "table_all.csv").is_file():  # only a dataset without ground truth
        meta = json.loads((results / "dataset" / "dataset.json").read_text())
        assert not meta["files"]["gt_poses"], f"{results} has ground truth but no table_all.csv"
        return
    table = pd.read_csv(results / "table_all.csv")
    rows = table[table.method == "descriptor_matcher_refined"].set_index("error")
    assert rows.loc["position", "registered"] == reg.sum()
    assert rows.loc["position", "queries"] == len(refined)


# `python -m descloc.cli localize` against CI's trained map: a dataset's own query photos get
# the workflow's poses; a photo of something else comes back unregistered with its reason
CI = REPO / "results" / "synthetic_ci"
CI_ARGS = ["--root", str(REPO), "--dataset", "synthetic_ci", "--configfile", "config/ci.yaml"]
POSE = ["qw", "qx", "qy", "qz", "tx", "ty", "tz"]
needs_ci_run = pytest.mark.skipif(
    not (CI / "localize" / "descriptor_matcher" / "poses.csv").is_file(),
    reason="no results/synthetic_ci/localize/descriptor_matcher/poses.csv: run the CI workflow "
    "first (snakemake --cores 2 --configfile config/datasets.yaml config/ci.yaml)",
)


def _localize(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """The command line, as a user runs it, from the repository root."""
    cmd = [sys.executable, "-m", "descloc.cli", "localize", *CI_ARGS, "--out", str(out), *args]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


@needs_ci_run
@pytest.mark.slow
@pytest.mark.parametrize(
    "method", ["descriptor_matcher", "sfm_baseline", "descriptor_matcher_refined"]
)
def test_cli_localize_gives_the_workflows_poses(method: str, tmp_path: Path) -> None:
    want_path = CI / "localize" / method / "poses.csv"
    if not want_path.is_file():
        pytest.skip(f"no {want_path.relative_to(REPO)}: run the CI workflow first")
    split = pd.read_csv(CI / "dataset" / "split.csv", dtype={"image": str})
    queries = [CI / "dataset" / "images" / n for n in split.image[split.split == "query"]]
    done = _localize(tmp_path, "--method", method, "--threads", "2", *map(str, queries))
    got = pd.read_csv(tmp_path / "poses.csv", dtype={"image": str}).set_index("image")
    want = pd.read_csv(want_path, dtype={"image": str}).set_index("image")
    assert sorted(got.index) == sorted(want.index) == sorted(split.image[split.split == "query"])
    got = got.loc[want.index]
    assert (got.registered.astype(str) == want.registered.astype(str)).all()
    assert (got.inliers == want.inliers).all() and (got.matches == want.matches).all()
    reg = want.registered.astype(str).str.lower() == "true"
    assert reg.any()
    diff = np.abs(got.loc[reg, POSE].to_numpy(float) - want.loc[reg, POSE].to_numpy(float))
    assert diff.max() <= 1e-6, diff.max()
    # the camera centre in the map frame, -R^T t of the workflow's pose
    from descloc.utils.geometry import Pose

    for name in want.index[reg]:
        w = want.loc[name]
        pose = Pose.from_quat_t(w[POSE[:4]].to_numpy(float), w[POSE[4:]].to_numpy(float))
        np.testing.assert_allclose(got.loc[name, ["cx", "cy", "cz"]].to_numpy(float),
                                   pose.center, atol=1e-6)  # fmt: skip
    # one line per photo, with its time; the dataset's own cameras were used
    for name in want.index:
        line = rf"^{re.escape(name)}: (registered|NOT registered), \d+ inliers / \d+ matches, "
        assert re.search(line + r"\d+\.\d\d s", done.stdout, re.M), (name, done.stdout)
    details = pd.read_csv(tmp_path / "details.csv", dtype={"image": str})
    assert details.intrinsics.str.startswith("the dataset's camera").all()
    # COLMAP's log lines (glog: "I20261224 12:00:00.000000 123 sift.cc:764] ...") in the log
    # file below --out, none on the console
    glog = re.compile(r"^[IWE]\d{8} [\d:.]+ +\d+ \w+\.cc:\d+\]", re.M)
    assert glog.search((tmp_path / "localize.log").read_text())
    assert not glog.search(done.stderr) and not glog.search(done.stdout), done.stderr[-2000:]


def _texture(path: Path) -> Path:
    """A photo of nothing in the map: random blocks over a checkerboard."""
    import cv2

    rng = np.random.default_rng(0)
    noise = cv2.resize((rng.random((60, 80)) * 255).astype(np.uint8), (640, 480),
                       interpolation=cv2.INTER_NEAREST)  # fmt: skip
    board = ((np.indices((480, 640)) // 40).sum(0) % 2 * 255).astype(np.uint8)
    cv2.imwrite(str(path), cv2.merge([noise, board, 255 - noise]))
    return path


TEMPLE = REPO.parent / "shared" / "data" / "middlebury" / "templeRing" / "templeR0001.png"


@needs_ci_run
@pytest.mark.slow
@pytest.mark.parametrize("photo", ["texture", "templering"])
def test_cli_localize_does_not_register_a_photo_of_something_else(
    photo: str, tmp_path: Path
) -> None:
    if photo == "templering" and not TEMPLE.is_file():
        pytest.skip(f"no {TEMPLE} (the shared data)")
    path = _texture(tmp_path / "texture.png") if photo == "texture" else TEMPLE
    done = _localize(tmp_path / "out", "--default-focal-factor", "1.2", "--figure", str(path))
    details = pd.read_csv(tmp_path / "out" / "details.csv", dtype={"image": str})
    assert details.image.tolist() == [path.name]
    assert details.registered.astype(str).str.lower().tolist() == ["false"]
    reason = details.reason[0]
    assert isinstance(reason, str) and reason.strip(), details
    assert f"{path.name}: NOT registered" in done.stdout and reason in done.stdout
    assert details.intrinsics[0].startswith("--default-focal-factor 1.2")
    assert (tmp_path / "out" / "figures" / f"{path.stem}.png").is_file()
