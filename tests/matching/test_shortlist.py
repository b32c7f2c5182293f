"""The candidate shortlist: the CCA space, exact top-L candidates, the exhaustive list."""

from __future__ import annotations

import numpy as np
from fixtures.descriptor_pairs import toy_pairs

from descloc.matching.matcher import MatcherOptions
from descloc.matching.shortlist import (
    CCA_MAX_ITER,
    CCASpace,
    ObservationShortlist,
    Shortlist,
    _t3,
    first_unique,
    root_sift,
)
from descloc.matching.training import train_matcher


def test_exhaustive_shortlist_lists_every_keypoint() -> None:
    sl = Shortlist(None, np.zeros((7, 32), np.float32), 3)
    cand = sl.candidates(np.zeros((4, 128), np.uint8))
    assert cand.shape == (4, 7) and (cand[2] == np.arange(7)).all()


def test_shortlist_candidates_are_the_exact_top_l() -> None:
    """The L most similar keypoints in the CCA space, best first, however many rows."""
    d3, pairs, sift = toy_pairs(k=300)
    opts = MatcherOptions(
        grid={"n_estimators": [4], "max_depth": [4]}, shortlist_fit_pairs=500, shortlist="cca"
    )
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
    # 3000 rows (more than one block of rows against 300 keypoints): the same top 20
    many = sl.candidates(d2.repeat(30, axis=0), 20)[::30]
    np.testing.assert_allclose(np.take_along_axis(sim, many, axis=1), want, atol=1e-5)


def test_cca_space_scores_equal_scikit_learns_cca_transform() -> None:
    """The space keeps its own centring and scaling, computed from the training rows: the scores
    equal those of scikit-learn's fitted CCA (bit for bit), whose transform uses its own."""
    from sklearn.cross_decomposition import CCA

    d3, pairs, sift = toy_pairs(k=300)
    pos = np.flatnonzero(pairs["label"] == 1)[::2]
    x3, x2 = d3[pairs["kp_index"][pos]], pairs["desc2d"][pos]
    space = CCASpace.fit(x3, x2, components=8)
    cca = CCA(n_components=8, max_iter=CCA_MAX_ITER).fit(_t3(x3), root_sift(x2))
    fresh = sift(np.arange(0, 300, 2))
    want3, want2 = cca.transform(_t3(d3).astype(np.float64), root_sift(fresh).astype(np.float64))
    np.testing.assert_array_equal(space.scores3d(d3), want3)
    np.testing.assert_array_equal(space.scores2d(fresh), want2)
    assert space.x_rotations.shape == (32, 8) and space.y_rotations.shape == (128, 8)
    assert np.ptp(want3) > 0.1  # the scores are not trivial


def test_first_unique_keeps_each_rows_first_distinct_labels_in_order() -> None:
    labels = np.array(
        [[5, 5, 3, 5, 7, 3, 9], [2, -1, 2, 2, -1, 2, 2], [-1, -1, -1, -1, -1, -1, -1]]
    )
    np.testing.assert_array_equal(
        first_unique(labels, 3), [[5, 3, 7], [2, 2, 2], [0, 0, 0]]
    )  # a row with fewer is padded with its first; a row with none with 0
    np.testing.assert_array_equal(first_unique(labels, 5)[0], [5, 3, 7, 9, 5])


def test_the_observation_shortlist_finds_the_keypoints_that_were_seen_like_the_query() -> None:
    """Each keypoint seen in 6 photos; a fresh view of it finds it among its 4 candidates in
    over 90 % of the queries, and the index is the same for the same seed and after saving."""
    d3, pairs, sift = toy_pairs(k=600)
    pos = pairs["label"] == 1
    sl = ObservationShortlist.build(pairs["desc2d"][pos], pairs["kp_index"][pos], 4,
                                    num_keypoints=600, seed=3)  # fmt: skip
    rows = np.arange(0, 600, 3)
    cand = sl.candidates(sift(rows), 100)  # at most its own length
    assert cand.shape == (rows.size, 4) and cand.max() < 600
    found = np.mean([r in c for r, c in zip(rows, cand, strict=True)])
    assert found > 0.9
    back = ObservationShortlist.from_dict(sl.to_dict())
    again = ObservationShortlist.build(pairs["desc2d"][pos], pairs["kp_index"][pos], 4,
                                       num_keypoints=600, seed=3)  # fmt: skip
    fresh = sift(rows)
    np.testing.assert_array_equal(back.candidates(fresh), sl.candidates(fresh))
    np.testing.assert_array_equal(again.candidates(fresh), sl.candidates(fresh))


def test_a_match_takes_the_point_of_its_keypoints_nearest_observation() -> None:
    """Keypoint 0 was seen as two sparse points (observations 0-1 of point A, 2 of point B),
    keypoint 1 as C: a query descriptor like observation 2 matched to keypoint 0 gets B, one
    like observation 0 gets A; a keypoint none of the row's observations is of gets NaN, and
    the localizer then uses the keypoint's own position. The points survive saving."""
    from descloc.localization.localizers import DescriptorMatcherLocalizer, LocalizeOptions
    from descloc.matching.matcher import Matcher

    rng = np.random.default_rng(0)
    d2 = rng.integers(0, 120, (4, 128)).astype(np.uint8)
    A, B, C = [1e6, 2.0, 3.0], [1e6 + 0.04, 2.0, 3.0], [-5.0, 0.5, 7.0]
    points = np.array([A, A, B, C])
    sl = ObservationShortlist.build(d2, np.array([0, 0, 0, 1]), 2, num_keypoints=3, seed=0,
                                    points=points)  # fmt: skip
    query = np.stack([d2[2], d2[0], d2[3]])
    cand, nn = sl.search(query, 2)
    assert nn[0, 0] == 2 and nn[1, 0] == 0 and nn[2, 0] == 3  # nearest first
    got = sl.nearest_points(nn, np.array([0, 0, 2]))
    np.testing.assert_array_equal(got[:2], [B, A])
    assert np.isnan(got[2]).all()  # keypoint 2: no observation of it
    back = ObservationShortlist.from_dict(sl.to_dict())
    np.testing.assert_array_equal(back.nearest_points(nn, np.array([1, 0, 0]))[0], C)
    own = np.array([[9.0, 9.0, 9.0], [8.0, 8.0, 8.0], [7.0, 7.0, 7.0]])
    matcher = Matcher(None, sl, 0.5, {}, np.arange(3), None, own)
    loc = DescriptorMatcherLocalizer(matcher, np.zeros((3, 3)), np.zeros((3, 32)),
                                     LocalizeOptions())  # fmt: skip
    np.testing.assert_array_equal(loc.match_points(np.array([0, 0, 2]), nn), [B, A, own[2]])
    np.testing.assert_array_equal(loc.match_points(np.array([0, 2]), None), own[[0, 2]])
    cloud = DescriptorMatcherLocalizer(matcher, np.ones((3, 3)), np.zeros((3, 32)),
                                       LocalizeOptions(keypoint_positions="cloud"))  # fmt: skip
    np.testing.assert_array_equal(cloud.points3D, np.ones((3, 3)))
