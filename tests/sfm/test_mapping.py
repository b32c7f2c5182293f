"""The sparse stage's mapping settings (descloc.sfm.incremental) reach COLMAP, and COLMAP's
hierarchical mapper's merged model is one model of every photo on the ground truth."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.dataset_files import dataset_inputs, sparse_outputs
from fixtures.options import step_options

from descloc.data import read_gt_poses
from descloc.sfm.incremental import incremental_mapping_options
from descloc.steps import sparse


def test_the_config_reaches_the_mapper():
    """sparse.mapper and its cluster sizes, and the global adjustments' tolerance, end up in
    COLMAP's options (the mappers themselves are run below and in bench/bench_mapping.py)."""
    sfm = sparse.stage_options(
        step_options(
            "m",
            sparse={
                "mapper": "hierarchical",
                "hierarchical_leaf_images": 40,
                "hierarchical_overlap_images": 7,
                "global_ba_tolerance": 1e-6,
            },
        ),
        seed=3,
        threads=2,
    ).sfm
    assert (sfm.mapper, sfm.hierarchical_leaf_images, sfm.hierarchical_overlap_images) == (
        "hierarchical",
        40,
        7,
    )
    colmap = incremental_mapping_options(sfm, fixed_intrinsics=True)
    assert colmap.ba_global_function_tolerance == 1e-6
    assert colmap.ba_global_frames_ratio == colmap.ba_global_points_ratio == 1.5
    default = sparse.stage_options(step_options("d"), seed=0, threads=2).sfm
    assert default.mapper == "incremental"
    # COLMAP's own: every iteration of every refinement round
    assert (
        incremental_mapping_options(default, fixed_intrinsics=True).ba_global_function_tolerance
        == 0
    )


def test_min_num_matches_leaves_weak_pairs_out_of_the_scene_graph(small_sparse: Path):
    """sparse.min_num_matches reaches COLMAP: the mapper's scene graph holds exactly the
    verified pairs of the database with at least that many inlier matches (counted here from
    the database's own rows), so a higher value leaves the weak pairs out."""
    with sqlite3.connect(small_sparse / "database.db") as db:
        inliers = [rows for (rows,) in db.execute("SELECT rows FROM two_view_geometries")]
    threshold = int(np.percentile([n for n in inliers if n >= 15], 50))
    counted = {}
    for value in (15, threshold):
        sfm = sparse.stage_options(
            step_options("m", sparse={"min_num_matches": value}), seed=0, threads=2
        ).sfm
        colmap = incremental_mapping_options(sfm, fixed_intrinsics=True)
        assert colmap.min_num_matches == value
        pipeline = pycolmap.IncrementalPipeline(
            colmap, pycolmap.Database.open(small_sparse / "database.db"),
            pycolmap.ReconstructionManager(),
        )  # fmt: skip
        counted[value] = pipeline.database_cache.correspondence_graph.num_image_pairs()
        assert counted[value] == sum(n >= value for n in inliers)
    assert counted[threshold] < counted[15]
    assert sparse.stage_options(step_options("d"), seed=0, threads=2).sfm.min_num_matches == 15


@pytest.mark.slow
def test_hierarchical_mapping_merges_its_clusters_into_one_model_on_the_ground_truth(
    small_synthetic_320: Path, tmp_path: Path, capfd: pytest.CaptureFixture
):
    """28 photos in clusters of at most 10 (and 4 shared): COLMAP maps several clusters (its
    log) and merges them into one model with all 28 photos, whose cameras lie on the ground
    truth after the stage's alignment as the incremental mapper's do."""
    out = tmp_path / "sparse"
    options = step_options(
        "small",
        sparse={
            "max_num_features": 2048,
            "mapper": "hierarchical",
            "hierarchical_leaf_images": 10,
            "hierarchical_overlap_images": 4,
        },
    )
    report = sparse.main(
        options, **dataset_inputs(small_synthetic_320), **sparse_outputs(out), threads=2
    )
    log = capfd.readouterr().err
    assert "Cluster 3 with" in log and "Merging clusters" in log, log[-2000:]
    assert report["registered"] == 28
    rec = pycolmap.Reconstruction(str(out / "model"))
    gt = read_gt_poses(small_synthetic_320 / "gt_poses.csv")
    errors = [np.linalg.norm(im.projection_center() - gt[im.name].center)
              for im in rec.images.values() if im.has_pose]  # fmt: skip
    assert len(errors) == 28
    assert np.median(errors) < 0.005 * 40.0  # as the exhaustive and the retrieval tests
