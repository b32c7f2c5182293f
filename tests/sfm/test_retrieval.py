"""Image pairs by retrieval (descloc.sfm.retrieval): similar images pair up, dissimilar ones
do not, the pairs are repeatable, and the sparse stage reconstructs from them alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.dataset_files import dataset_inputs, sparse_outputs
from fixtures.options import step_options

from descloc.data import read_gt_poses
from descloc.sfm.incremental import SparseOptions, imported_pairs
from descloc.sfm.retrieval import retrieval_pairs, sequential_pairs, write_pairs
from descloc.steps import sparse


def scene_descriptors(
    rng: np.random.Generator, n_per_group: int, per_image: int = 300
) -> dict[str, np.ndarray]:
    """Two groups of images ("a*", "b*"): each image's SIFT are noisy copies of its group's
    own 40 prototypes (the two groups share none)."""
    protos = {g: rng.integers(0, 120, (40, 128)) for g in "ab"}
    out = {}
    for g in "ab":
        for i in range(n_per_group):
            pick = protos[g][rng.integers(0, 40, per_image)]
            out[f"{g}{i:02d}.jpg"] = np.clip(pick + rng.integers(-3, 4, pick.shape), 0, 255)
    return {k: v.astype(np.uint8) for k, v in out.items()}


def test_similar_images_pair_up_and_dissimilar_ones_do_not():
    desc = scene_descriptors(np.random.default_rng(0), 6)
    pairs = retrieval_pairs(desc, neighbours=3, words=64, seed=0)
    assert pairs == sorted(set(pairs)) and all(a < b for a, b in pairs)
    assert all(a[0] == b[0] for a, b in pairs), pairs  # within a group only
    for name in desc:  # every image has its 3 neighbours (at least)
        assert sum(name in p for p in pairs) >= 3
    assert len(pairs) < 12 * 11 // 2
    assert retrieval_pairs(desc, neighbours=3, words=64, seed=0) == pairs  # repeatable
    with pytest.raises(ValueError, match="neighbours must be >= 1"):
        retrieval_pairs(desc, neighbours=0)


def test_sequential_pairs_join_each_frame_to_the_next_ones_in_name_order():
    names = ["seq2/frame00002.png", "seq1/frame00002.png", "seq2/frame00001.png",
             "seq1/frame00001.png", "seq1/frame00003.png"]  # fmt: skip
    assert sequential_pairs(names, overlap=1) == [
        ("seq1/frame00001.png", "seq1/frame00002.png"),
        ("seq1/frame00002.png", "seq1/frame00003.png"),
        ("seq1/frame00003.png", "seq2/frame00001.png"),
        ("seq2/frame00001.png", "seq2/frame00002.png"),
    ]
    two = sequential_pairs(names, overlap=2)
    assert len(two) == 4 + 3 and ("seq1/frame00001.png", "seq1/frame00003.png") in two
    assert len(sequential_pairs(names, overlap=10)) == 5 * 4 // 2  # all pairs, none twice
    with pytest.raises(ValueError, match="overlap must be >= 1"):
        sequential_pairs(names, overlap=0)


def test_sequential_retrieval_matches_the_union_of_both_pair_lists():
    """Two groups that share no SIFT: retrieval alone never joins them; with the sequential
    pairs, the last frames of group a and the first of group b (next in name order) are
    matched too, and every retrieved pair is kept."""
    desc = scene_descriptors(np.random.default_rng(0), 6, per_image=40)  # 480 words at most
    options = SparseOptions(retrieval_neighbours=3, sequential_overlap=2)
    retrieved = imported_pairs(desc, options, matcher="retrieval")
    both = imported_pairs(desc, options, matcher="sequential_retrieval")
    assert retrieved == retrieval_pairs(desc, neighbours=3, seed=0)
    assert set(retrieved) < set(both) and both == sorted(both)
    assert set(both) == set(retrieved) | set(sequential_pairs(list(desc), overlap=2))
    assert {p for p in both if p[0][0] != p[1][0]} == {
        ("a04.jpg", "b00.jpg"), ("a05.jpg", "b00.jpg"), ("a05.jpg", "b01.jpg")}  # fmt: skip


def test_pair_list_is_colmaps_format(tmp_path: Path):
    path = write_pairs(tmp_path / "pairs.txt", [("a.jpg", "train/b.jpg")])
    assert path.read_text() == "a.jpg train/b.jpg\n"
    with pytest.raises(ValueError, match="spaces"):
        write_pairs(tmp_path / "bad.txt", [("a b.jpg", "c.jpg")])


@pytest.mark.slow
def test_sparse_stage_reconstructs_from_retrieval_pairs(
    small_synthetic_320: Path, tmp_path: Path, capfd: pytest.CaptureFixture
):
    """matcher auto on the 28-image scene with exhaustive_max_images 20 is retrieval (here 8
    neighbours): far fewer pairs than the 378 of exhaustive matching, every image registered,
    the model on the ground truth; with global_ba_ratio 3 COLMAP adjusts the whole model only
    a few times (its log; at 1.1 it is after almost every image)."""
    out = tmp_path / "sparse"
    options = step_options(
        "small",
        sparse={
            "max_num_features": 2048,
            "matcher": "auto",
            "exhaustive_max_images": 20,
            "retrieval_neighbours": 8,
            "global_ba_ratio": 3.0,
        },
    )
    report = sparse.main(
        options, **dataset_inputs(small_synthetic_320), **sparse_outputs(out), threads=2
    )
    db = pycolmap.Database.open(out / "database.db")
    try:
        matched = db.num_matched_image_pairs()  # the pairs COLMAP matched
    finally:
        db.close()
    assert 28 * 8 // 2 <= matched < 28 * 27 // 2 * 0.6
    assert report["registered"] == 28
    log = capfd.readouterr().err
    assert 1 <= log.count("Retriangulation and Global bundle adjustment") <= 6, log[-2000:]
    rec = pycolmap.Reconstruction(str(out / "model"))
    gt = read_gt_poses(small_synthetic_320 / "gt_poses.csv")
    errors = [np.linalg.norm(im.projection_center() - gt[im.name].center)
              for im in rec.images.values() if im.has_pose]  # fmt: skip
    assert np.median(errors) < 0.005 * 40.0  # as the exhaustive stage's test
