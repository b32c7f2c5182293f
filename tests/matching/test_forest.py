"""The compiled forest scores candidate pairs exactly as scikit-learn's predict_proba."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.ensemble import RandomForestClassifier

from descloc.matching.forest import CompiledForest
from descloc.matching.matcher import pair_features


def _data(rng: np.random.Generator, k: int = 80, n: int = 60, d3: int = 32):
    desc3d = rng.random((k, d3), dtype=np.float32)
    desc2d = rng.integers(0, 256, (n, 128)).astype(np.uint8)
    return desc3d, desc2d


@pytest.mark.parametrize("depth", [3, 12, None])
def test_compiled_forest_equals_predict_proba(depth: int | None) -> None:
    rng = np.random.default_rng(0)
    desc3d, desc2d = _data(rng)
    # labels that depend on both halves, so splits use 3D and 2D features
    x = pair_features(desc3d[rng.integers(0, 80, 4000)], desc2d[rng.integers(0, 60, 4000)])
    y = ((x[:, 3] > 0.5) ^ (x[:, 40] > 128) | (x[:, 100] < 30)).astype(int)
    forest = RandomForestClassifier(n_estimators=9, max_depth=depth, min_samples_leaf=2,
                                    random_state=0).fit(x, y)  # fmt: skip
    cf = CompiledForest(forest)
    assert cf.depth.max() >= min(depth or 4, 4)
    cand = rng.integers(0, 80, (60, 45))  # 45 > one lockstep group of pairs
    got = cf.score_candidates(desc3d, desc2d, cand, threads=2)
    rows = pair_features(desc3d[cand.reshape(-1)], np.repeat(desc2d, 45, axis=0))
    want = forest.predict_proba(rows)[:, 1].reshape(cand.shape)
    assert got.shape == cand.shape and got.dtype == np.float32
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert np.ptp(want) > 0.5  # the forest is not constant: the comparison means something
    # thread count does not change a score
    np.testing.assert_array_equal(cf.score_candidates(desc3d, desc2d, cand, threads=1), got)


def test_compiled_forest_early_exit_gives_the_same_scores() -> None:
    """early_exit stops a group's walk once all its pairs are at leaves: on trees whose leaves
    lie at many depths (unlimited depth, pure leaves), every score is the same bit for bit as
    the full fixed-depth walk, and both equal predict_proba."""
    rng = np.random.default_rng(5)
    desc3d, desc2d = _data(rng)
    x = pair_features(desc3d[rng.integers(0, 80, 4000)], desc2d[rng.integers(0, 60, 4000)])
    # one shallow pure region (x[:, 2] > 0.7) and a deep, noisy rest
    y = np.where(x[:, 2] > 0.7, 1, (x[:, 50] + 40 * x[:, 9] + rng.normal(0, 20, 4000) > 150))
    forest = RandomForestClassifier(n_estimators=5, random_state=0).fit(x, y.astype(int))
    cf = CompiledForest(forest)
    leaves = [e.tree_.compute_node_depths()[e.tree_.children_left < 0] for e in forest.estimators_]
    assert min(d.min() for d in leaves) <= 4 < cf.depth.min()  # walks can stop early
    cand = rng.integers(0, 80, (60, 70))
    rows = pair_features(desc3d[cand.reshape(-1)], np.repeat(desc2d, 70, axis=0))
    want = forest.predict_proba(rows)[:, 1].reshape(cand.shape)
    full = cf.score_candidates(desc3d, desc2d, cand)
    early = cf.score_candidates(desc3d, desc2d, cand, early_exit=True)
    np.testing.assert_array_equal(early, full)
    np.testing.assert_allclose(early, want, rtol=0, atol=1e-6)
    part = cf.score_candidates(desc3d, desc2d, cand, trees=slice(1, 3), early_exit=True)
    whole_walks = cf.score_candidates(desc3d, desc2d, cand, trees=slice(1, 3))
    np.testing.assert_array_equal(part, whole_walks)


def test_compiled_forest_thresholds_are_exact_at_ties() -> None:
    """Values exactly at a split threshold go left, as in scikit-learn (x <= t)."""
    rng = np.random.default_rng(1)
    desc3d = np.repeat(np.arange(4, dtype=np.float32)[:, None], 32, axis=1)
    desc2d = np.repeat((np.arange(4) * 50).astype(np.uint8)[:, None], 128, axis=1)
    x = pair_features(desc3d[rng.integers(0, 4, 400)], desc2d[rng.integers(0, 4, 400)])
    y = (x[:, 0] + x[:, 40] / 50 > 3).astype(int)
    forest = RandomForestClassifier(n_estimators=5, random_state=0).fit(x, y)
    cand = np.tile(np.arange(4), (4, 1))
    got = CompiledForest(forest).score_candidates(desc3d, desc2d, cand)
    rows = pair_features(desc3d[cand.reshape(-1)], np.repeat(desc2d, 4, axis=0))
    np.testing.assert_allclose(got.reshape(-1), forest.predict_proba(rows)[:, 1], atol=1e-6)


def test_compiled_forest_rejects_bad_input() -> None:
    rng = np.random.default_rng(2)
    desc3d, desc2d = _data(rng, k=10, n=5)
    x = pair_features(desc3d[rng.integers(0, 10, 200)], desc2d[rng.integers(0, 5, 200)])
    forest = RandomForestClassifier(n_estimators=2, random_state=0).fit(x, x[:, 0] > 0.5)
    with pytest.raises(ValueError, match="no positive class 1"):
        CompiledForest(RandomForestClassifier(n_estimators=2).fit(x, np.where(x[:, 0] > 0.5, 2, 3)))
    cf = CompiledForest(forest)
    with pytest.raises(IndexError, match="0..9"):
        cf.score_candidates(desc3d, desc2d, np.full((5, 2), 10))
    with pytest.raises(ValueError, match="candidates"):
        cf.score_candidates(desc3d, desc2d, np.zeros((4, 2), np.int64))
    with pytest.raises(ValueError, match="features"):
        cf.score_candidates(desc3d[:, :16], desc2d, np.zeros((5, 2), np.int64))
    assert cf.score_candidates(desc3d, desc2d, np.zeros((5, 0), np.int64)).shape == (5, 0)


def test_compiled_forest_scores_a_range_of_its_trees() -> None:
    """trees=slice: the mean over those trees only (the cascade's partial score), equal to
    the mean of those estimators' predict_proba; partial sums recombine to the full score."""
    rng = np.random.default_rng(3)
    desc3d, desc2d = _data(rng)
    x = pair_features(desc3d[rng.integers(0, 80, 3000)], desc2d[rng.integers(0, 60, 3000)])
    y = ((x[:, 5] > 0.4) ^ (x[:, 60] > 100)).astype(int)
    forest = RandomForestClassifier(n_estimators=10, max_depth=8, random_state=0).fit(x, y)
    cf = CompiledForest(forest)
    assert cf.num_trees == 10
    cand = rng.integers(0, 80, (60, 7))
    rows = pair_features(desc3d[cand.reshape(-1)], np.repeat(desc2d, 7, axis=0))
    head = cf.score_candidates(desc3d, desc2d, cand, trees=slice(0, 3))
    want = np.mean([e.predict_proba(rows)[:, 1] for e in forest.estimators_[:3]], axis=0)
    np.testing.assert_allclose(head.reshape(-1), want, atol=1e-6)
    tail = cf.score_candidates(desc3d, desc2d, cand, trees=slice(3, None))
    full = cf.score_candidates(desc3d, desc2d, cand)
    np.testing.assert_allclose((3 * head + 7 * tail) / 10, full, atol=1e-6)
    assert np.abs(head - full).max() > 0.05  # three trees are not the forest
    with pytest.raises(ValueError, match="selects none"):
        cf.score_candidates(desc3d, desc2d, cand, trees=slice(10, None))
