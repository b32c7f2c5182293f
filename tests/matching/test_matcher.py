"""The Descriptor-Matcher: grouped validation, forest grid, CCA shortlist and its recall curve,
save/load; on synthetic descriptor pairs whose 2D side is a noisy function of the 3D side."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from descloc.matching.matcher import (
    MatcherOptions,
    Shortlist,
    _auto_length,
    load_matcher,
    save_matcher,
    train_matcher,
)

SMALL_GRID = {"n_estimators": [16], "max_depth": [8, 12], "min_samples_leaf": [2]}


def _toy_pairs(k: int = 600, obs: int = 6, neg_ratio: int = 4, seed: int = 0):
    """3D descriptors (K, 32) >= 0 unit-norm; each keypoint's 2D descriptors are a fixed random
    linear image of its 3D descriptor plus noise (uint8, like COLMAP's SIFT)."""
    rng = np.random.default_rng(seed)
    d3 = np.abs(rng.normal(size=(k, 32))).astype(np.float32)
    d3 /= np.linalg.norm(d3, axis=1, keepdims=True)
    proj = np.abs(rng.normal(size=(32, 128)))

    def sift(rows: np.ndarray) -> np.ndarray:
        x = d3[rows] @ proj + 0.05 * np.abs(rng.normal(size=(rows.size, 128)))
        return np.clip(np.round(255 * x / x.max(axis=1, keepdims=True)), 0, 255).astype(np.uint8)

    pos_kp = np.repeat(np.arange(k), obs)
    pos_d2 = sift(pos_kp)
    neg_kp = rng.integers(0, k, pos_kp.size * neg_ratio)
    other = (neg_kp + rng.integers(1, k, neg_kp.size)) % k  # a different keypoint's 2D side
    neg_d2 = sift(other)
    pairs = {
        "kp_index": np.concatenate([pos_kp, neg_kp]),
        "label": np.concatenate([np.ones(pos_kp.size, np.uint8), np.zeros(neg_kp.size, np.uint8)]),
        "desc2d": np.concatenate([pos_d2, neg_d2]),
    }
    return d3, pairs, sift


def test_training_reports_grouped_validation_and_learns(tmp_path: Path) -> None:
    d3, pairs, sift = _toy_pairs()
    options = MatcherOptions(grid=SMALL_GRID, shortlist_fit_pairs=2000, seed=1)
    matcher, report = train_matcher(desc3d=d3, pairs=pairs, options=options)
    assert report["grouped_by"] == "3D keypoint"
    assert report["validation_keypoints"] == pytest.approx(0.15 * 600, abs=2)
    assert len(report["grid"]) == 2 and report["chosen"] in [t["settings"] for t in report["grid"]]
    v = report["validation"]
    # validation negatives include shortlist hard negatives: harder than random ones
    assert v["roc_auc"] > 0.6  # learnable on unseen keypoints; chance is 0.5
    assert 0 <= v["shortlist_top1"] <= 1 and v["shortlist_top1_queries"] > 0
    assert 0 < v["precision"] <= 1 and 0 < v["recall"] <= 1
    # the shortlist finds true partners far above chance (random recall@L = L / K)
    curve = {int(k): r for k, r in report["shortlist"]["recall"].items()}
    assert curve[10] > 5 * 10 / 600
    assert all(
        a <= b for a, b in zip(list(curve.values())[:-1], list(curve.values())[1:], strict=True)
    )
    assert 1 <= report["shortlist"]["length"] <= options.shortlist_max_length
    # scores: a fresh true pair beats a fresh wrong pair on average
    rows = np.arange(0, 600, 7)
    good = matcher.score(d3[rows], sift(rows))
    bad = matcher.score(d3[rows], sift((rows + 1) % 600))
    assert good.mean() > bad.mean() + 0.05 and np.mean(good > bad) > 0.6
    json.dumps(report)

    path = save_matcher(tmp_path / "model" / "matcher.joblib", matcher)
    back = load_matcher(path, d3)
    fresh = sift(rows)
    np.testing.assert_array_equal(back.score(d3[rows], fresh), matcher.score(d3[rows], fresh))
    cand = back.shortlist.candidates(sift(rows), 25)
    assert cand.shape == (rows.size, 25)
    assert np.mean([r in c for r, c in zip(rows, cand, strict=True)]) > 25 / 600 * 5
    # query-time scoring (compiled forest) equals scikit-learn's on the same pairs
    by_pair = back.score(d3[cand.reshape(-1)], np.repeat(fresh, 25, axis=0)).reshape(cand.shape)
    np.testing.assert_allclose(back.score_candidates(d3, fresh, cand), by_pair, atol=1e-6)
    with pytest.raises(ValueError, match="3D descriptors"):
        load_matcher(path, np.zeros((10, 16), np.float32))


def test_training_is_seeded() -> None:
    d3, pairs, sift = _toy_pairs(k=300)
    opts = MatcherOptions(grid={"n_estimators": [8], "max_depth": [6]}, shortlist_fit_pairs=500)
    a, ra = train_matcher(desc3d=d3, pairs=pairs, options=opts)
    b, rb = train_matcher(desc3d=d3, pairs=pairs, options=opts)
    assert ra["validation"] == rb["validation"]
    rows = np.arange(300)
    fresh = sift(rows)
    np.testing.assert_array_equal(a.score(d3, fresh), b.score(d3, fresh))


def test_exhaustive_shortlist_lists_every_keypoint() -> None:
    sl = Shortlist(None, np.zeros((7, 32), np.float32), 3)
    cand = sl.candidates(np.zeros((4, 128), np.uint8))
    assert cand.shape == (4, 7) and (cand[2] == np.arange(7)).all()


def test_auto_length_rule() -> None:
    k = 1000
    # recall rises fast to 50, then at the random rate 1/K: the list stops at 50
    curve = {10: 0.2, 25: 0.3, 50: 0.4, 100: 0.4 + 50 / k, 200: 0.4 + 150 / k}
    assert _auto_length(curve, k, 200) == 50
    steep = {10: 0.1, 50: 0.3, 100: 0.5, 200: 0.7, 400: 0.9}
    assert _auto_length(steep, k, 150) == 100  # capped below the next length


def test_bad_options_and_pairs() -> None:
    with pytest.raises(ValueError, match="unknown forest settings"):
        MatcherOptions(grid={"n_trees": [3]})
    with pytest.raises(ValueError, match="shortlist"):
        MatcherOptions(shortlist="faiss")  # type: ignore[arg-type]
    d3, pairs, _ = _toy_pairs(k=50)
    pairs["label"][:] = 1
    with pytest.raises(ValueError, match="positives and negatives"):
        train_matcher(desc3d=d3, pairs=pairs, options=MatcherOptions(grid=SMALL_GRID))


def test_shortlist_candidates_are_the_exact_top_l() -> None:
    """The faiss index returns the L most similar keypoints in the CCA space, best first."""
    d3, pairs, sift = _toy_pairs(k=300)
    opts = MatcherOptions(grid={"n_estimators": [4], "max_depth": [4]}, shortlist_fit_pairs=500)
    matcher, _ = train_matcher(desc3d=d3, pairs=pairs, options=opts)
    sl = matcher.shortlist
    d2 = sift(np.arange(0, 300, 3))
    sim = sl.embed2d(d2) @ sl.z3.T
    cand = sl.candidates(d2, 20)
    got = np.take_along_axis(sim, cand, axis=1)
    want = -np.sort(-sim, axis=1)[:, :20]
    np.testing.assert_allclose(got, want, atol=1e-5)  # same similarities, in the same order
    assert all(len(set(c)) == 20 for c in cand)
    full = sl.candidates(d2, 10_000)  # longer than the map: every keypoint, best first
    assert full.shape == (d2.shape[0], 300)
    np.testing.assert_array_equal(full[:, 0], np.argmax(sim, axis=1))
