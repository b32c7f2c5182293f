"""ζ-matching training pairs on the reduced synthetic scene: positives follow the tracks and are
geometrically right under the ground-truth poses; negatives are farther than β."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.options import step_options

from descloc.data import images_in, read_cameras, read_gt_poses, read_split
from descloc.features3d.features import (
    Features3DOptions,
    compute_features3d,
    read_features3d,
    write_features3d,
)
from descloc.matching.train_pairs import (
    PairsOptions,
    build_training_pairs,
    read_pairs,
    train_tracks,
)
from descloc.pointcloud.formats import read_point_cloud
from descloc.sfm.sift import read_database_features
from descloc.steps import train_matcher, train_pairs

pytestmark = pytest.mark.slow
# alpha = 3 h and beta = 50 h of the full scene's map (h 2.25 cm), in metres
ABSOLUTE = {"units": "absolute", "alpha": 0.0675, "beta": 1.125}


@pytest.fixture(scope="module")
def scene_features(small_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3D SIFT + RIFT on the reduced scene's scanner cloud (a metric map in the GT frame)."""
    cloud = read_point_cloud(small_synthetic / "scanner.ply")
    # lengths in h (the scanner cloud's spacing): the geometry this module's tests were set at
    features = compute_features3d(cloud, Features3DOptions(units="spacing"))
    return write_features3d(tmp_path_factory.mktemp("f3d") / "sift3d_rift.npz", features)


def _train(small_synthetic: Path) -> set[str]:
    split = read_split(small_synthetic / "split.csv")
    return set(images_in(split, "train"))


def test_pairs_stage_and_positives_project_onto_their_keypoints(
    small_synthetic: Path, small_sparse: Path, scene_features: Path, tmp_path: Path
) -> None:
    out = tmp_path / "train" / "pairs.npz"
    report = train_pairs.main(
        # the reduced scene's 200k-point scanner cloud is ~2x sparser than the full scene's
        # MVS map (h 2.25 cm); alpha = 3 h of the full scene keeps the test at its geometry
        step_options(train_pairs=ABSOLUTE),
        features=scene_features,
        model=small_sparse / "model",
        database=small_sparse / "database.db",
        split=small_synthetic / "split.csv",
        pairs=out,
        report=out.with_suffix(".json"),
    )
    print(f"reduced scene: h {report['spacing']:.4f} m, {report['keypoints_3d']} keypoints")
    saved = json.loads(out.with_suffix(".json").read_text())
    assert saved["positives"] == report["positives"] > 1000
    assert saved["negatives"] == round(8 * saved["positives"])
    assert 0 < saved["keypoints_with_pairs"] <= saved["keypoints_3d"]
    pairs = read_pairs(out)
    names = pairs["image_names"]
    train = _train(small_synthetic)
    assert set(names) <= train  # no query observation makes a pair

    pos = pairs["label"] == 1
    assert (pairs["distance"][pos] < saved["alpha"]).all()
    assert (pairs["distance"][~pos] > saved["beta"]).all()

    # the 2D descriptors are the database's, at the tracks' keypoint indices
    feats = read_database_features(small_sparse / "database.db", list(names))
    for row in np.flatnonzero(pos)[:: max(1, pos.sum() // 200)]:
        f = feats[names[pairs["image_index"][row]]]
        k = pairs["point2D_idx"][row]
        np.testing.assert_array_equal(pairs["desc2d"][row], f.descriptors[k])
        np.testing.assert_array_equal(pairs["points2D"][row], f.points2D[k])

    # geometry with the GROUND-TRUTH poses: the 3D keypoint lands near its 2D keypoint
    kp = read_features3d(scene_features).points3D.astype(np.float64)
    gt, cams = (
        read_gt_poses(small_synthetic / "gt_poses.csv"),
        read_cameras(small_synthetic / "cameras.csv"),
    )
    err = np.empty(int(pos.sum()))
    for j, row in enumerate(np.flatnonzero(pos)):
        name = names[pairs["image_index"][row]]
        pose, c = gt[name], cams[name]
        cam = c.to_pycolmap()
        x = pose.R @ kp[pairs["kp_index"][row]] + pose.t
        err[j] = np.linalg.norm(cam.img_from_cam(x[None])[0] - pairs["points2D"][row])
    within = float(np.mean(err <= 6.0))
    print(
        f"positives {err.size}: reprojection with GT poses median {np.median(err):.2f} px, "
        f"p90 {np.percentile(err, 90):.2f} px, within 6 px {within:.3f}"
    )
    assert within >= 0.9

    # each pair's sparse point, and the keypoints triangulated from their positives: with the
    # ground-truth poses they reproject closer to the positives' SIFT keypoints than the
    # cloud's points do (the SfM's precision, not the map's)
    rec = pycolmap.Reconstruction(str(small_sparse / "model"))
    for row in np.flatnonzero(pos)[:: max(1, pos.sum() // 50)]:
        want = rec.points3D[int(pairs["point3D_id"][row])].xyz
        np.testing.assert_array_equal(pairs["point3D_xyz"][row], want)
    tri = pairs["keypoint_xyz"]
    assert tri.dtype == np.float64 and tri.shape == kp.shape
    moved = pairs["keypoint_triangulated"]
    assert (
        saved["triangulation"]["triangulated"]
        == int(moved.sum())
        > 0.8 * np.unique(pairs["kp_index"][pos]).size
    )
    np.testing.assert_array_equal(tri[~moved], kp[~moved])
    err_tri = np.empty(int(pos.sum()))
    for j, row in enumerate(np.flatnonzero(pos)):
        name = names[pairs["image_index"][row]]
        pose, cam = gt[name], cams[name].to_pycolmap()
        x = pose.R @ tri[pairs["kp_index"][row]] + pose.t
        err_tri[j] = np.linalg.norm(cam.img_from_cam(x[None])[0] - pairs["points2D"][row])
    print(f"triangulated keypoints: reprojection with GT poses median {np.median(err_tri):.2f} px")
    assert np.median(err_tri) < 0.5 * np.median(err)


def test_tracks_lose_their_query_observations(small_synthetic: Path, small_sparse: Path) -> None:
    rec = pycolmap.Reconstruction(str(small_sparse / "model"))
    train = _train(small_synthetic)
    tracks = train_tracks(rec, train, min_observations=2)
    assert set(tracks.image_names) <= train
    counts = np.bincount(tracks.obs_point, minlength=tracks.points3D.shape[0])
    assert counts.min() >= 2
    # every observation listed is in the model's track of that point
    for r in range(0, tracks.obs_point.size, max(1, tracks.obs_point.size // 100)):
        p = rec.points3D[int(tracks.point_ids[tracks.obs_point[r]])]
        ids = {(e.image_id, e.point2D_idx) for e in p.track.elements}
        name = tracks.image_names[tracks.obs_image[r]]
        image_id = next(im.image_id for im in rec.images.values() if im.name == name)
        assert (image_id, int(tracks.obs_idx[r])) in ids
    stricter = train_tracks(rec, train, min_observations=4)
    assert stricter.points3D.shape[0] < tracks.points3D.shape[0]


def test_pairs_are_seeded_and_alpha_controls_them(
    small_synthetic: Path, small_sparse: Path, scene_features: Path
) -> None:
    f = read_features3d(scene_features)
    kw = dict(
        features=f,
        model_dir=small_sparse / "model",
        database=small_sparse / "database.db",
        train=_train(small_synthetic),
    )
    a, ra = build_training_pairs(**kw, options=PairsOptions(seed=3))
    b, _ = build_training_pairs(**kw, options=PairsOptions(seed=3))
    c, _ = build_training_pairs(**kw, options=PairsOptions(seed=4))
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["kp_index"], c["kp_index"])  # only the negatives differ
    np.testing.assert_array_equal(a["kp_index"][a["label"] == 1], c["kp_index"][c["label"] == 1])
    _, wide = build_training_pairs(**kw, options=PairsOptions(alpha=6.0))
    assert wide["positives"] > ra["positives"]
    # absolute units: alpha in metres equal to 3 h gives the same positives
    h = float(f.meta["spacing"])
    _, ab = build_training_pairs(
        **kw, options=PairsOptions(units="absolute", alpha=3 * h, beta=50 * h)
    )
    assert ab["positives"] == ra["positives"]


def test_bad_pairs_options() -> None:
    with pytest.raises(ValueError, match="alpha < beta"):
        PairsOptions(alpha=10, beta=5)
    with pytest.raises(ValueError, match="units"):
        PairsOptions(units="feet")  # type: ignore[arg-type]
    with pytest.raises(FileNotFoundError, match="pairs.npz"):
        read_pairs(Path("/nonexistent/pairs.npz"))


def test_chain_localizes_queries_of_the_reduced_scene(
    small_synthetic: Path, small_sparse: Path, scene_features: Path, tmp_path: Path
) -> None:
    """pairs -> matcher -> Descriptor-Matcher localization of the reduced scene's 4 queries,
    and the SfM baseline on the same queries (the scene's scanner cloud is the map).

    No false registration means: a registered Descriptor-Matcher pose rests on true matches,
    i.e. its inliers lie near their ground-truth projections. Its position error is not
    bounded per query: 22-57 true matches on the scene's near-planar wall (the two poses most
    off, 0.52 and 0.57 m, at depths of 6.3-7.3 and 7.3-9.0 m) leave it weakly constrained.
    On 2026-12-20 six fresh SfM runs gave errors of 0.04-0.57 m, and one CI run 1.28 m /
    9.1 deg; in the five runs inspected every inlier was within 6.2 px of its ground-truth
    projection (threshold 4 px)."""
    import pandas as pd

    from descloc.evaluation.metrics import localization_errors
    from descloc.localization.localizers import (
        BaselineLocalizer,
        DescriptorMatcherLocalizer,
        LocalizeOptions,
        localize_queries,
    )
    from descloc.localization.sfm_baseline import BaselineIndex, BaselineOptions
    from descloc.sfm.sift import SiftOptions

    train_pairs.main(
        step_options(train_pairs=ABSOLUTE),
        features=scene_features,
        model=small_sparse / "model",
        database=small_sparse / "database.db",
        split=small_synthetic / "split.csv",
        pairs=tmp_path / "pairs.npz",
        report=tmp_path / "pairs.json",
    )
    report = train_matcher.main(
        step_options(matcher={"grid": {"n_estimators": [32], "max_depth": [24]}}),
        features=scene_features,
        pairs=tmp_path / "pairs.npz",
        pairs_report=tmp_path / "pairs.json",
        matcher=tmp_path / "matcher.joblib",
        validation=tmp_path / "validation.json",
        threads=2,
    )
    print(f"validation: {report['validation']}, shortlist {report['shortlist']['recall']}")
    from descloc.matching.matcher import load_matcher

    f = read_features3d(scene_features)
    # the reduced scene's forest learns from about a quarter of the full scene's pairs and its
    # queries keep only 30-45 correct matches of 1000: at the default budget (500k pairs) one
    # fresh SfM run registered 1 of 4 (inlier ratios 0.028, 0.029 < 0.03), at 800k 4 of 4;
    # that measurement was with every query feature and the whole forest on every pair
    options = LocalizeOptions(
        sift=SiftOptions(max_num_features=4096),
        pair_budget=800_000,
        max_query_features=None,
        prefilter_trees=None,
    )
    split = read_split(small_synthetic / "split.csv")
    queries = images_in(split, "query")
    gt = read_gt_poses(small_synthetic / "gt_poses.csv")
    cams = read_cameras(small_synthetic / "cameras.csv")
    dm = DescriptorMatcherLocalizer(
        load_matcher(tmp_path / "matcher.joblib", f.descriptors), f.points3D, f.descriptors, options
    )
    train = _train(small_synthetic)
    index = BaselineIndex.build(
        small_sparse / "model", small_sparse / "database.db", train, BaselineOptions()
    )
    for name, localizer, bound in (
        ("descriptor_matcher", dm, 0.25),
        ("sfm_baseline", BaselineLocalizer(index, BaselineOptions()), 0.05),
    ):
        results = localize_queries(
            localizer, image_dir=small_synthetic / "images", names=queries, cameras=cams,
            model=None, options=options,
        )  # fmt: skip
        rows = [r.row() for r in results]
        for r in results:  # a count of the forest's pairs, apart from the timings
            assert "pairs" not in r.timing
            if name == "descriptor_matcher":
                assert 0 < r.pairs_scored <= options.pair_budget
            else:
                assert r.pairs_scored is None
        err = localization_errors(pd.DataFrame(rows), gt, method=name, queries=queries,
                                  unit="m")  # fmt: skip
        print(name, err.to_string())
        reg = err[err.registered]
        assert len(reg) >= 3, (name, [r.reason for r in results])
        assert reg.position_error_m.median() < bound and reg.rotation_error_deg.median() < 2.0
        if name == "sfm_baseline":
            assert (reg.position_error_m < 0.05).all()
            continue
        for r in results:  # no false registration: the inliers are true matches
            if not r.registered:
                continue
            g, cam = gt[r.image], cams[r.image].to_pycolmap()
            proj = cam.img_from_cam((g.R @ r.inlier_points3D.T).T + g.t)
            off = np.linalg.norm(proj - r.inlier_points2D, axis=1)
            # chance inliers of a wrong pose would lie anywhere in the image: one in 1500
            # within 8 px of its ground-truth projection on these 640 x 480 images
            near = off < 2 * options.threshold_px(cam.width, cam.height)
            assert near.mean() >= 0.9, (r.image, r.inliers, np.round(np.sort(off), 1))


def test_the_matcher_needs_the_pairs_report(tmp_path: Path) -> None:
    """α and β come from pairs.json (the matcher's hard negatives must be farther than β);
    a missing report, or one without them, is an error, never a default of 0 (before: both
    silently 0, so hard negatives could be near-duplicates of the positive)."""
    from descloc.errors import InputError, MissingInputError
    from descloc.matching.train_pairs import read_pairs_report

    with pytest.raises(MissingInputError, match="No training-pair report"):
        read_pairs_report(tmp_path / "pairs.json")
    (tmp_path / "pairs.json").write_text(json.dumps({"alpha": 0.05, "positives": 10}))
    with pytest.raises(InputError, match="beta must be a positive number, got None"):
        read_pairs_report(tmp_path / "pairs.json")
    (tmp_path / "pairs.json").write_text('{"alpha": 0.05, "beta": NaN}')
    with pytest.raises(InputError, match="beta must be a positive number"):
        read_pairs_report(tmp_path / "pairs.json")
    (tmp_path / "pairs.json").write_text(json.dumps({"alpha": 0.05, "beta": 1.2}))
    assert read_pairs_report(tmp_path / "pairs.json")["beta"] == 1.2
