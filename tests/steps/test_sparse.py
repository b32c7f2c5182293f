"""The sparse stage, on the reduced scene at 320x240: SfM over train + query, unregistered
images recorded, ground-truth alignment from the train centres, COLMAP frame kept where there
is no ground truth."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.dataset_files import dataset_inputs, set_files, sparse_outputs
from fixtures.options import step_options

from descloc.data import read_gt_poses
from descloc.steps import sparse

pytestmark = pytest.mark.slow  # runs the workflow, a reconstruction or a rendering


def run_sparse(dataset: str, d: Path, out: Path) -> dict:
    """Rule sparse on dataset folder ``d`` into ``out`` (2048 SIFT features per image)."""
    options = step_options(dataset, sparse={"max_num_features": 2048})
    return sparse.main(options, **dataset_inputs(d), **sparse_outputs(out), threads=2)


def test_sparse_stage_aligns_to_ground_truth(small_synthetic_320: Path, tmp_path: Path) -> None:
    # a corrupt image must be recorded as unregistered, not crash the stage
    corrupt = small_synthetic_320.parent / "dataset_corrupt"
    shutil.copytree(small_synthetic_320, corrupt)
    bad = corrupt / "images" / "query" / "0001.jpg"
    bad.write_bytes(b"not a jpeg at all")
    out = tmp_path / "sparse"
    report = run_sparse("small", corrupt, out)

    unregistered = (out / "unregistered.txt").read_text().split()
    assert "query/0001.jpg" in unregistered
    assert report["registered"] >= 26  # of 28: at most the corrupt one and one more missing
    rec = pycolmap.Reconstruction(str(out / "model"))
    assert rec.num_reg_images() == report["registered"]
    assert (out / "database.db").stat().st_size > 0

    saved = json.loads((out / "alignment.json").read_text())
    assert saved["aligned"] is True
    assert saved["train_centres_used"] == report["train_registered"]
    # the model is in the ground-truth frame and metres: centres within 0.5% of the scene
    # size (~40 m diagonal -> 0.2 m); SfM on this scene does far better, bound kept honest
    gt = read_gt_poses(corrupt / "gt_poses.csv")
    errors = [
        np.linalg.norm(im.projection_center() - gt[im.name].center)
        for im in rec.images.values()
        if im.has_pose
    ]
    assert np.median(errors) < 0.005 * 40.0
    assert saved["train"]["position_median"] == pytest.approx(
        np.median([r["position_error"] for r in saved["per_image"] if r["split"] == "train"])
    )


def test_without_ground_truth_keeps_colmap_frame(small_synthetic_320: Path, tmp_path: Path) -> None:
    """dataset.json decides: a gt_poses.csv (and cameras.csv) that the dataset says it does
    not have (e.g. left by another format's ingestion) is not used."""
    ds = tmp_path / "nogt"
    shutil.copytree(small_synthetic_320, ds)
    set_files(ds, gt_poses=False, cameras=False)
    out = tmp_path / "sparse"
    report = run_sparse("nogt", ds, out)
    assert report["aligned"] is False
    assert "model units" in report["reason"]
    assert pycolmap.Reconstruction(str(out / "model")).num_reg_images() >= 26
