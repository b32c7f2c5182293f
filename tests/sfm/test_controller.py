"""descloc.sfm.controller: COLMAP's incremental mapping loop run from Python gives COLMAP's
own models, and its one difference, the global adjustments' direct-solver limit, reaches
Ceres."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.options import step_options

from descloc.data import read_gt_poses, read_split
from descloc.sfm.align import AlignOptions, align_to_ground_truth
from descloc.sfm.controller import (
    COLMAP_DIRECT_SOLVER_MAX_IMAGES,
    global_adjustment_options,
    incremental_mapping,
)
from descloc.sfm.incremental import SparseOptions, incremental_mapping_options
from descloc.steps import sparse


def _mapping_options() -> pycolmap.IncrementalPipelineOptions:
    # one thread: COLMAP's RANSAC and adjustments repeat bit for bit
    return incremental_mapping_options(SparseOptions(deterministic=True), fixed_intrinsics=True)


def _map(kind: str, database: Path, images: Path, out: Path, **kw) -> pycolmap.Reconstruction:
    db = out / "database.db"
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(database, db)  # mapping reads the database only; each run its own copy
    if kind == "colmap":
        models = pycolmap.incremental_mapping(
            db, images, out / "sparse", options=_mapping_options()
        )
    else:
        models = incremental_mapping(db, images, out / "sparse", _mapping_options(), **kw)
    assert len(models) == 1, {k: m.num_reg_images() for k, m in models.items()}
    assert (out / "sparse" / "0" / "images.bin").is_file()  # written as COLMAP writes them
    return models[0]


def _centres(rec: pycolmap.Reconstruction) -> dict[str, np.ndarray]:
    return {im.name: im.projection_center() for im in rec.images.values() if im.has_pose}


@pytest.fixture(scope="module")
def colmap_model(small_sparse: Path, small_synthetic: Path, tmp_path_factory) -> tuple:
    out = tmp_path_factory.mktemp("colmap_loop")
    images = small_synthetic / "images"
    return _map("colmap", small_sparse / "database.db", images, out), images


def test_the_python_loop_gives_colmaps_model(small_sparse: Path, colmap_model, tmp_path: Path):
    """With COLMAP's solver limit, every registered image, its pose and the 3D points are
    COLMAP's own (the same steps in the same order, so bit for bit)."""
    colmap, images = colmap_model
    ours = _map("ours", small_sparse / "database.db", images, tmp_path / "ours")
    assert colmap.num_reg_images() == ours.num_reg_images() == 28
    assert ours.num_points3D() == colmap.num_points3D() > 1000
    for image_id in colmap.reg_image_ids():
        a = colmap.image(image_id).cam_from_world().matrix()
        b = ours.image(image_id).cam_from_world().matrix()
        assert ours.image(image_id).name == colmap.image(image_id).name
        np.testing.assert_array_equal(b, a)
    for point_id, point in colmap.points3D.items():
        np.testing.assert_array_equal(ours.points3D[point_id].xyz, point.xyz)


def test_the_solver_limit_reaches_the_global_adjustments(
    small_sparse: Path, small_synthetic: Path, colmap_model, tmp_path: Path
):
    """A limit of 2 images puts every global adjustment of the 28 photos on iterative Schur
    (COLMAP: dense Schur up to 50): the model is no longer COLMAP's bit for bit, and still
    every photo on the ground truth."""
    options = _mapping_options()
    small = global_adjustment_options(options, 2).ceres
    assert (
        small.max_num_images_direct_dense_cpu_solver,
        small.max_num_images_direct_sparse_cpu_solver,
    ) == (1, 2)
    large = global_adjustment_options(options, 3000).ceres
    assert (
        large.max_num_images_direct_dense_cpu_solver,
        large.max_num_images_direct_sparse_cpu_solver,
    ) == (50, 3000)
    colmaps = options.get_global_bundle_adjustment()  # unchanged, COLMAP's limit
    assert colmaps.ceres.max_num_images_direct_sparse_cpu_solver == COLMAP_DIRECT_SOLVER_MAX_IMAGES
    assert global_adjustment_options(options, 2).ceres.solver_options.function_tolerance == (
        colmaps.ceres.solver_options.function_tolerance
    )  # the rest is COLMAP's
    colmap, images = colmap_model
    ours = _map("ours", small_sparse / "database.db", images, tmp_path / "ours",
                direct_solver_max_images=2)  # fmt: skip
    a, b = _centres(colmap), _centres(ours)
    assert set(a) == set(b) and len(b) == 28
    assert max(np.abs(a[n] - b[n]).max() for n in a) > 1e-9  # another solver, other last bits
    gt = read_gt_poses(small_synthetic / "gt_poses.csv")
    train = set(read_split(small_synthetic / "split.csv").query("split == 'train'").image)
    align_to_ground_truth(ours, gt, train=train, options=AlignOptions())
    errors = [np.linalg.norm(c - gt[n].center) for n, c in _centres(ours).items()]
    assert np.median(errors) < 0.005 * 40.0  # the stage's accuracy checks' bound


def test_the_config_chooses_the_loop():
    """sparse.direct_solver_max_images reaches the options; its default is COLMAP's own limit
    (COLMAP's loop), and the hierarchical mapper, whose loop is COLMAP's, refuses another."""
    sfm = sparse.stage_options(
        step_options("m", sparse={"direct_solver_max_images": 3000}), seed=0, threads=2
    ).sfm
    assert sfm.direct_solver_max_images == 3000
    default = sparse.stage_options(step_options("d"), seed=0, threads=2).sfm
    assert default.direct_solver_max_images == COLMAP_DIRECT_SOLVER_MAX_IMAGES == 1000
    with pytest.raises(ValueError, match="sparse.direct_solver_max_images 3000: only the incr"):
        SparseOptions(mapper="hierarchical", direct_solver_max_images=3000)
