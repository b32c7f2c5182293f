"""The Descriptor-Matcher: grouped validation, forest grid, the shortlist's recall curve and
length, save/load; on synthetic descriptor pairs whose 2D side is a noisy function of the 3D
side."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fixtures.descriptor_pairs import toy_pairs

from descloc.matching.matcher import MATCHER_VERSION, MatcherOptions, load_matcher, save_matcher
from descloc.matching.training import _auto_length, train_matcher

SMALL_GRID = {"n_estimators": [16], "max_depth": [8, 12], "min_samples_leaf": [2]}


@pytest.mark.slow
def test_training_reports_grouped_validation_and_learns(tmp_path: Path) -> None:
    d3, pairs, sift = toy_pairs()
    options = MatcherOptions(grid=SMALL_GRID, shortlist_fit_pairs=2000, seed=1, shortlist="cca")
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


def test_a_matcher_of_an_older_format_is_refused_by_name(tmp_path: Path) -> None:
    """Version 1 stored the shortlist as a scikit-learn CCA object: loading names the file, the
    versions and what to do instead of failing on a missing key."""
    import joblib

    path = tmp_path / "matcher.joblib"
    meta = {"version": 1, "layout": {"dims": 160}}
    joblib.dump({"forest": None, "cca": None, "length": 5, "threshold": 0.5, "meta": meta}, path)
    want = rf"matcher.joblib: matcher format version 1, but this code reads {MATCHER_VERSION}"
    with pytest.raises(ValueError, match=want + ".*rerun the train_matcher step"):
        load_matcher(path, np.zeros((10, 32), np.float32))


@pytest.mark.slow
def test_training_is_seeded() -> None:
    d3, pairs, sift = toy_pairs(k=300)
    opts = MatcherOptions(grid={"n_estimators": [8], "max_depth": [6]}, shortlist_fit_pairs=500)
    a, ra = train_matcher(desc3d=d3, pairs=pairs, options=opts)
    b, rb = train_matcher(desc3d=d3, pairs=pairs, options=opts)
    assert ra["validation"] == rb["validation"]
    rows = np.arange(300)
    fresh = sift(rows)
    np.testing.assert_array_equal(a.score(d3, fresh), b.score(d3, fresh))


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
    d3, pairs, _ = toy_pairs(k=50)
    pairs["label"][:] = 1
    with pytest.raises(ValueError, match="positives and negatives"):
        train_matcher(desc3d=d3, pairs=pairs, options=MatcherOptions(grid=SMALL_GRID))


@pytest.mark.slow
def test_queries_search_only_the_keypoints_it_was_trained_on(tmp_path: Path) -> None:
    """search_keypoints trained (the default): the shortlist holds only the 3D keypoints with
    a positive training pair (a scan's unphotographed keypoints only distract), and keeps
    them through save/load; the localizer matches against those same keypoints. all: every
    keypoint."""
    from descloc.localization.localizers import DescriptorMatcherLocalizer, LocalizeOptions

    d3, pairs, _ = toy_pairs()
    unseen = np.isin(pairs["kp_index"], np.arange(100)) & (pairs["label"] == 1)
    rows = [k for k in pairs if k != "image_names"]  # one entry per pair (image_names: photos)
    pairs |= {k: np.asarray(pairs[k])[~unseen] for k in rows}  # keypoints 0-99: no photo
    matcher, report = train_matcher(
        desc3d=d3, pairs=pairs, options=MatcherOptions(grid=SMALL_GRID, seed=1)
    )
    np.testing.assert_array_equal(matcher.searched, np.arange(100, 600))
    assert report["searched_keypoints"] == {"rule": "trained", "count": 500, "of": 600}
    # which photos saw each searched keypoint: every one of them all 6 (toy_pairs)
    assert matcher.visibility.shape == (500, 6) and matcher.visibility.nnz == 500 * 6
    back = load_matcher(save_matcher(tmp_path / "m.joblib", matcher), d3)
    np.testing.assert_array_equal(back.searched, np.arange(100, 600))
    assert back.shortlist.candidates(d3[:5, :1].repeat(128, 1), 500).max() < 500
    points = np.arange(600 * 3, dtype=float).reshape(600, 3)
    loc = DescriptorMatcherLocalizer(back, points, d3, LocalizeOptions(keypoint_positions="cloud"))
    np.testing.assert_array_equal(loc.points3D, points[100:])
    np.testing.assert_array_equal(loc.desc3d, d3[100:].astype(np.float32))
    every, _ = train_matcher(
        desc3d=d3, pairs=pairs,
        options=MatcherOptions(grid=SMALL_GRID, seed=1, search_keypoints="all"),
    )  # fmt: skip
    np.testing.assert_array_equal(every.searched, np.arange(600))


@pytest.mark.slow
def test_cascade_scores_the_kept_candidates_with_the_whole_forest() -> None:
    """localize.prefilter_trees: each feature keeps its prefilter_keep best candidates by the
    first trees' partial score, and those are scored by the whole forest (their scores equal
    the full forest's); with prefilter_keep >= the shortlist's length, nothing changes."""
    from descloc.localization.localizers import DescriptorMatcherLocalizer, LocalizeOptions

    d3, pairs, sift = toy_pairs()
    d2 = sift(np.arange(40))
    grid = {"n_estimators": [12], "max_depth": [10], "min_samples_leaf": [2]}
    opts = MatcherOptions(grid=grid, seed=2, shortlist="cca")  # distinct candidates per row
    matcher, _ = train_matcher(desc3d=d3, pairs=pairs, options=opts)
    points = np.zeros((len(d3), 3))
    off = DescriptorMatcherLocalizer(
        matcher, points, d3, LocalizeOptions(prefilter_trees=None, keypoint_positions="cloud")
    )
    cand = matcher.shortlist.candidates(d2, 30)
    full = matcher.score_candidates(off.desc3d, d2, cand)
    head = matcher.score_candidates(off.desc3d, d2, cand, trees=slice(0, 3))
    s0, c0 = off.score(d2, cand)
    np.testing.assert_array_equal(c0, cand)
    np.testing.assert_array_equal(s0, full)
    on = DescriptorMatcherLocalizer(
        matcher,
        points,
        d3,
        LocalizeOptions(prefilter_trees=3, prefilter_keep=5, keypoint_positions="cloud"),
    )
    s1, c1 = on.score(d2, cand)
    assert c1.shape == (40, 5)
    for j in range(40):
        pos = [int(np.flatnonzero(cand[j] == c)[0]) for c in c1[j]]
        assert pos == sorted(pos)  # a subset of the shortlist, in its order ...
        np.testing.assert_allclose(s1[j], full[j, pos], atol=1e-6)  # ... scored in full ...
        assert head[j, pos].min() >= np.sort(head[j])[-5]  # ... the best five by three trees
    rows = np.arange(40)
    same = c1[rows, np.argmax(s1, axis=1)] == cand[rows, np.argmax(full, axis=1)]
    assert same.mean() > 0.5  # mostly the full forest's choice
    wide = DescriptorMatcherLocalizer(
        matcher,
        points,
        d3,
        LocalizeOptions(prefilter_trees=3, prefilter_keep=30, keypoint_positions="cloud"),
    )
    np.testing.assert_array_equal(wide.score(d2, cand)[0], full)


@pytest.mark.slow
def test_the_forest_is_chosen_by_what_it_visits_not_by_the_clock(monkeypatch) -> None:
    """Among forests of equal shortlist top-1 the cheapest wins, cheapest by nodes visited
    per pair, a count: a clock that makes the deepest forest look the fastest changes
    nothing (before: measured microseconds chose, so a loaded machine picked max_depth 12
    where a quiet one picked 24, and the same config gave another table)."""
    import time

    import descloc.matching.training as m

    d3, pairs, _ = toy_pairs()
    grid = {"n_estimators": [8], "max_depth": [2, 4, 8], "min_samples_leaf": [2]}
    options = MatcherOptions(grid=grid, shortlist_fit_pairs=2000, seed=1)
    monkeypatch.setattr(m, "TOP1_TOLERANCE", 1.0)  # every forest ties: the cost decides
    _, quiet = train_matcher(desc3d=d3, pairs=pairs, options=options)
    calls = iter(range(1, 10**6))
    clock = [0.0]
    real = time.perf_counter

    def deep_is_fast() -> float:  # every interval shorter than the one before: the later
        clock[0] += 1.0 / next(calls)  # (deeper) forests of the grid look the fastest
        return clock[0]

    monkeypatch.setattr(m.time, "perf_counter", deep_is_fast)
    _, loaded = train_matcher(desc3d=d3, pairs=pairs, options=options)
    monkeypatch.setattr(m.time, "perf_counter", real)
    assert quiet["chosen"] == loaded["chosen"] == quiet["grid"][0]["settings"]
    costs = [t["nodes_per_pair"] for t in quiet["grid"]]
    assert costs == sorted(costs) and costs[0] < costs[-1]


@pytest.mark.slow
def test_the_observation_shortlist_is_trained_saved_and_loaded(tmp_path: Path) -> None:
    """shortlist observations: the forest is trained as with cca (the same forest), the
    shortlist indexes the positives' 2D descriptors, its recall from the other photos is
    reported, and it comes back from the file unchanged."""
    d3, pairs, sift = toy_pairs(k=300)
    small = {"grid": {"n_estimators": [8], "max_depth": [8]}, "shortlist_fit_pairs": 1000,
             "max_tuning_pairs": 4000, "max_training_pairs": 6000, "top1_queries": 100,
             "seed": 2}  # fmt: skip
    cca = MatcherOptions(**small)
    obs = MatcherOptions(**small, shortlist="observations", observation_length=8)
    m_cca, _ = train_matcher(desc3d=d3, pairs=pairs, options=cca)
    m_obs, r_obs = train_matcher(desc3d=d3, pairs=pairs, options=obs)
    rows = np.arange(0, 300, 3)
    fresh = sift(rows)
    np.testing.assert_array_equal(m_obs.score(d3[rows], fresh), m_cca.score(d3[rows], fresh))
    recall = r_obs["shortlist"]["observations"]["recall_other_photos"]
    assert recall["8"] > 0.9 and list(recall.values()) == sorted(recall.values())
    assert r_obs["shortlist"]["observations"]["observations"] == 300 * 6
    cand = m_obs.shortlist.candidates(fresh, 500)
    assert cand.shape == (rows.size, 8)
    assert np.mean([r in c for r, c in zip(rows, cand, strict=True)]) > 0.9
    back = load_matcher(save_matcher(tmp_path / "m.joblib", m_obs), d3)
    np.testing.assert_array_equal(back.shortlist.candidates(fresh, 500), cand)
    # which photos saw each keypoint: toy_pairs' keypoints were all seen by photos 0-5
    assert m_obs.visibility.shape == (300, 6) and m_obs.visibility.nnz == 300 * 6
    assert (back.visibility != m_obs.visibility).nnz == 0
    with pytest.raises(ValueError, match="observation_length"):
        MatcherOptions(shortlist="observations", observation_length=0)


def test_keypoint_visibility_marks_the_photos_of_each_searched_keypoints_positives() -> None:
    """Row i holds the photos of the positives of keypoint searched[i], once each; negatives
    and keypoints not searched add nothing."""
    from descloc.matching.training import keypoint_visibility

    pairs = {
        "kp_index": np.array([0, 0, 2, 2, 2, 1, 0, 3]),
        "image_index": np.array([0, 3, 1, 1, 2, 0, 2, 1]),
        "label": np.array([1, 1, 1, 1, 1, 0, 0, 1], np.uint8),
        "image_names": np.array(["a", "b", "c", "d"]),
    }
    vis = keypoint_visibility(pairs, np.array([0, 2]))
    assert vis.shape == (2, 4)
    np.testing.assert_array_equal(vis.toarray(), [[1, 0, 0, 1], [0, 1, 1, 0]])
