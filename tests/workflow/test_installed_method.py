"""A fourth localization method added as another package adds one, with no file of the project
changed: tests/plugins/nearest_train_camera.py, installed here into a folder on the path with
an entry point of the group ``descloc.methods`` (a package's metadata, as pip writes it). The
workflow's dry run plans its chunks, its poses and its place in the evaluation; the chunk step
and ``descloc.cli localize`` run it on CI's trained reduced scene, and agree."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fixtures.workflow_helpers import REPO, job_inputs, snakemake

from descloc.localization import methods
from descloc.paths import DatasetPaths

PLUGIN = REPO / "tests" / "plugins" / "nearest_train_camera.py"
NAME = "nearest_train_camera"
CI = DatasetPaths("synthetic_ci", base=REPO)
CI_CONFIG = [str(REPO / "config/datasets.yaml"), str(REPO / "config/ci.yaml")]
POSE = ["qw", "qx", "qy", "qz", "tx", "ty", "tz"]


@pytest.fixture
def installed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """The plugin installed into a folder on this process's path and its children's
    (PYTHONPATH), found through its entry point; taken out afterwards."""
    site = tmp_path / "site"
    info = site / "nearest_train_camera-1.0.dist-info"
    info.mkdir(parents=True)
    shutil.copy(PLUGIN, site / PLUGIN.name)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: nearest-train-camera\n"
                                   "Version: 1.0\n")  # fmt: skip
    (info / "entry_points.txt").write_text(
        f"[{methods.ENTRY_POINTS}]\n{NAME} = nearest_train_camera:METHOD\n"
    )
    monkeypatch.syspath_prepend(str(site))
    path = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(site), path) if p))
    methods._installed.cache_clear()
    yield site
    methods._installed.cache_clear()


def test_the_registry_finds_an_installed_method(installed: Path) -> None:
    assert methods.names() == [methods.PAPER, methods.REFINED, methods.BASELINE, NAME]
    assert methods.localizers()[-1] == NAME and NAME not in methods.refiners()


@pytest.mark.slow
def test_the_dry_run_plans_an_installed_method(installed: Path, tmp_path: Path) -> None:
    proc = snakemake("-n", "--forceall", "--configfile", *CI_CONFIG, "--directory",
                     str(tmp_path / "w"), "--", "results/synthetic_ci/table.csv")  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = job_inputs(proc.stdout)
    # its chunks: the localize_chunk jobs that read its own file (and the common ones)
    chunks = [j for j in jobs["localize_chunk"] if "results/synthetic_ci/sparse/database.db" in j]
    assert chunks, "no localize_chunk job of the installed method"
    assert all("results/synthetic_ci/dataset/split.csv" in job for job in chunks)
    merged = [j for j in jobs["localize"] if any(f"/localize/{NAME}/chunks/" in f for f in j)]
    assert len(merged) == 1 and len(merged[0]) == len(chunks) + 1  # its chunks, dataset.json
    assert len(jobs["localize"]) == 4  # each method's merge
    (evaluate,) = jobs["evaluate"]
    assert f"results/synthetic_ci/localize/{NAME}/poses.csv" in evaluate


needs_ci_run = pytest.mark.skipif(
    not (CI.database.is_file() and CI.model.is_dir() and CI.split.is_file()),
    reason="no trained results/synthetic_ci (sparse/database.db, sparse/model): run the CI "
    "workflow first (snakemake --cores 2 --configfile config/datasets.yaml config/ci.yaml)",
)


@needs_ci_run
@pytest.mark.slow
def test_the_chunk_step_and_the_command_line_run_an_installed_method(
    installed: Path, tmp_path: Path
) -> None:
    """Each query gets the pose of a train camera of the SfM model (not identity: the train
    camera that the plugin's reason names), and the command line gives the chunk step's
    poses."""
    import pycolmap

    from descloc.config import load_config_files
    from descloc.steps import localize_chunk

    cfg = load_config_files([Path(p) for p in CI_CONFIG], base_dir=REPO)
    params = cfg.params("synthetic_ci")
    files = methods.job_inputs(NAME, CI, params, 0)
    options = methods.job_options(NAME, params, dataset="synthetic_ci", seed=cfg.seed,
                                  chunk=0, chunks=1)  # fmt: skip
    results = localize_chunk.main(options, **files, chunk=tmp_path / "0.csv",
                                  inliers=tmp_path / "0.inliers.npz",
                                  query_features=tmp_path / "0.features.npz")  # fmt: skip
    split = pd.read_csv(CI.split, dtype={"image": str})
    queries = sorted(split.image[split.split == "query"])
    train = set(split.image[split.split == "train"])
    assert sorted(r.image for r in results) == queries
    model = pycolmap.Reconstruction(str(CI.model))
    by_name = {im.name: im.cam_from_world() for im in model.images.values()}
    for r in results:
        assert r.registered, r.reason
        chosen = r.reason.removeprefix("nearest train camera ")
        assert chosen in train
        np.testing.assert_allclose(r.R, by_name[chosen].rotation.matrix(), atol=1e-12)
        np.testing.assert_allclose(r.t, by_name[chosen].translation, atol=1e-12)
        assert np.linalg.norm(r.t) > 0.1  # a real camera, not the identity
    cmd = [sys.executable, "-m", "descloc.cli", "localize", "--root", str(REPO), "--dataset",
           "synthetic_ci", "--configfile", "config/ci.yaml", "--method", NAME, "--out",
           str(tmp_path / "cli"), *(str(CI.images / q) for q in queries)]  # fmt: skip
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    got = pd.read_csv(tmp_path / "cli" / "poses.csv", dtype={"image": str}).set_index("image")
    want = pd.read_csv(tmp_path / "0.csv", dtype={"image": str}).set_index("image")
    assert sorted(got.index) == queries
    diff = np.abs(got.loc[queries, POSE].to_numpy(float) - want.loc[queries, POSE].to_numpy(float))
    assert diff.max() <= 1e-6  # the user frame, written to 15 significant figures
