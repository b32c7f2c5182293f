"""The SfM baseline localizer: indexed 2D-3D matching with a ratio test against another 3D
point, one-to-one, then pycolmap's absolute pose; on a scene built here (a COLMAP model and
database written by the test) and, where the sparse stage's outputs are present, on herzjesu25."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.mvs_scene import add_tracks

from descloc.data import Camera, images_in
from descloc.localization.sfm_baseline import (
    BaselineIndex,
    BaselineOptions,
    localize_baseline,
)
from descloc.sfm.sift import Features2D
from descloc.utils.geometry import Pose, rotation_error_deg

REPO = Path(__file__).resolve().parents[2]
WIDTH, HEIGHT, FOCAL = 640, 480, 525.0
CAMERA = Camera(
    model="PINHOLE", width=WIDTH, height=HEIGHT, params=(FOCAL, FOCAL, WIDTH / 2, HEIGHT / 2)
)
INDEXES = ("hnsw", "exact")


def _look_at(center: np.ndarray, target: np.ndarray) -> Pose:
    """World-to-camera pose of a camera at ``center`` looking at ``target`` (y down)."""
    z = target - center
    z = z / np.linalg.norm(z)
    x = np.cross(np.array([0.0, -1.0, 0.0]), z)
    x = x / np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return Pose.from_center(R, center)


def _project(pose: Pose, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP pixels of ``X`` and whether each lies in front and inside the image."""
    xc = X @ pose.R.T + pose.t
    uv = FOCAL * xc[:, :2] / xc[:, 2:3] + np.array([WIDTH / 2, HEIGHT / 2])
    inside = (xc[:, 2] > 0) & (uv[:, 0] > 0) & (uv[:, 0] < WIDTH)
    inside &= (uv[:, 1] > 0) & (uv[:, 1] < HEIGHT)
    return uv, inside


def _noisy(base: np.ndarray, rng: np.random.Generator, amplitude: int = 4) -> np.ndarray:
    """A SIFT-like re-observation of ``base`` descriptors: small integer noise."""
    noise = rng.integers(-amplitude, amplitude + 1, base.shape)
    return np.clip(base.astype(int) + noise, 0, 255).astype(np.uint8)


@dataclass
class Scene:
    model: Path
    database: Path
    train: set[str]
    X: np.ndarray  # (M, 3) points
    base: np.ndarray  # (M, 128) their descriptors
    query_pose: Pose


def _write_scene(root: Path, seed: int = 0) -> Scene:
    """400 random points on a slab seen by 4 train cameras; a COLMAP model (tracks) and a
    database (keypoints, descriptors) of the train images, as the sparse stage leaves them."""
    rng = np.random.default_rng(seed)
    M = 400
    X = rng.uniform([-2.0, -1.5, -0.4], [2.0, 1.5, 0.4], (M, 3))
    base = rng.integers(0, 100, (M, 128)).astype(np.uint8)
    centers = [np.array([6 * np.sin(a), 0.3 * i - 0.4, -6 * np.cos(a)]) for i, a in
               enumerate(np.radians([-25.0, -8.0, 8.0, 25.0]))]  # fmt: skip
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, "PINHOLE", FOCAL, WIDTH, HEIGHT)
    cam.params = list(CAMERA.params)
    rec.add_camera_with_trivial_rig(cam)
    db_path = root / "database.db"
    db = pycolmap.Database.open(str(db_path))
    db.write_camera(cam, use_camera_id=True)
    tracks: list[list[tuple[int, int]]] = [[] for _ in range(M)]
    names = []
    for image_id, c in enumerate(centers, start=1):
        name = f"train{image_id}.png"
        names.append(name)
        pose = _look_at(c, np.zeros(3))
        uv, inside = _project(pose, X)
        idx = np.flatnonzero(inside)
        # 30 clutter keypoints without a 3D point, first, so keypoint index != point order
        clutter = rng.uniform([0, 0], [WIDTH, HEIGHT], (30, 2))
        pts = np.concatenate([clutter, uv[idx] + rng.normal(0, 0.3, (idx.size, 2))])
        desc = np.concatenate([rng.integers(0, 100, (30, 128)), _noisy(base[idx], rng)])
        image = pycolmap.Image(name=name, camera_id=1, image_id=image_id)
        image.points2D = pycolmap.Point2DList([pycolmap.Point2D(xy) for xy in pts])
        rot = pycolmap.Rotation3d(pose.R)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rot, pose.t))
        for k, i in enumerate(idx):
            tracks[i].append((image_id, 30 + k))
        db.write_image(pycolmap.Image(name=name, camera_id=1, image_id=image_id), True)
        kp = np.zeros((pts.shape[0], 6), np.float32)
        kp[:, :2] = pts
        kp[:, 2] = kp[:, 5] = 2.0
        db.write_keypoints(image_id, kp)
        db.write_descriptors(
            image_id,
            pycolmap.FeatureDescriptors(pycolmap.FeatureExtractorType.SIFT, desc.astype(np.uint8)),
        )
    db.close()
    add_tracks(rec, X, tracks, min_track_length=2)
    model = root / "model"
    model.mkdir()
    rec.write_binary(str(model))
    query_pose = _look_at(np.array([1.0, -0.5, -5.5]), np.array([0.1, 0.05, 0.0]))
    return Scene(model, db_path, set(names), X, base, query_pose)


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    return _write_scene(tmp_path_factory.mktemp("baseline_scene"))


def _query(scene: Scene, seed: int = 1, n_clutter: int = 300) -> tuple[Features2D, np.ndarray]:
    """The query's SIFT: its visible points (0.3 px noise) among random clutter, shuffled;
    returns the features and the true point of each keypoint (-1: clutter)."""
    rng = np.random.default_rng(seed)
    uv, inside = _project(scene.query_pose, scene.X)
    idx = np.flatnonzero(inside)
    pts = np.concatenate([uv[idx] + rng.normal(0, 0.3, (idx.size, 2)),
                          rng.uniform([0, 0], [WIDTH, HEIGHT], (n_clutter, 2))])  # fmt: skip
    desc = np.concatenate([_noisy(scene.base[idx], rng), rng.integers(0, 100, (n_clutter, 128))])
    truth = np.concatenate([idx, np.full(n_clutter, -1)])
    perm = rng.permutation(truth.size)
    f = Features2D(
        pts[perm].astype(np.float32),
        np.full(truth.size, 2.0, np.float32),
        desc[perm].astype(np.uint8),
    )
    return f, truth[perm]


def _errors(pose: Pose, R: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    est = Pose(R, t)
    return float(np.linalg.norm(est.center - pose.center)), rotation_error_deg(pose.R, est.R)


@pytest.mark.parametrize("kind", INDEXES)
def test_build_match_and_localize_synthetic(scene: Scene, kind: str) -> None:
    options = BaselineOptions(index=kind)
    index = BaselineIndex.build(scene.model, scene.database, scene.train, options)
    rec = pycolmap.Reconstruction(str(scene.model))
    assert index.points3D.shape[0] == rec.num_points3D() > 300
    assert len(index) == sum(p.track.length() for p in rec.points3D.values())
    # the index maps every observation to its own point: ids and positions agree with the model
    for row in (0, index.points3D.shape[0] // 2, index.points3D.shape[0] - 1):
        pid = int(index.point_ids[row])
        np.testing.assert_allclose(index.points3D[row], rec.points3D[pid].xyz)

    features, truth = _query(scene)
    kp, pt = index.match(features.descriptors)
    xyz_true = scene.X[truth[kp]]
    correct = (truth[kp] >= 0) & np.all(np.abs(index.points3D[pt] - xyz_true) < 1e-9, axis=1)
    n_visible = int((truth >= 0).sum())
    assert correct.mean() > 0.99, "matches go to the wrong point"
    assert correct.sum() > 0.9 * n_visible, "the ratio test rejects correct matches"
    assert np.unique(pt).size == pt.size and np.unique(kp).size == kp.size  # one-to-one

    result = localize_baseline(index, features, CAMERA.to_pycolmap(), options)
    assert result.registered, result.reason
    assert result.reason == ""
    assert result.num_matches == kp.size and result.num_inliers >= 0.95 * correct.sum()
    assert set(result.seconds) == {"match", "pose"}
    again = localize_baseline(index, features, CAMERA.to_pycolmap(), options)
    np.testing.assert_array_equal(again.cam_from_world_R, result.cam_from_world_R)  # seeded
    np.testing.assert_array_equal(again.cam_from_world_t, result.cam_from_world_t)
    pos, rot = _errors(scene.query_pose, result.cam_from_world_R, result.cam_from_world_t)
    print(f"{kind}: {result.num_inliers}/{result.num_matches} inliers, {pos:.5f} m, {rot:.4f} deg")
    assert pos < 0.01 and rot < 0.1


def _ratio_index(kind: str, k: int = 16) -> tuple[BaselineIndex, np.ndarray, np.ndarray]:
    """Point 0: 5 near-duplicate observations of ``a``; point 1: ``b``; points 2..41: far
    random descriptors. ``a`` and ``b`` are equidistant from ``m``."""
    rng = np.random.default_rng(3)
    m = np.full(128, 60.0)
    delta = rng.choice([-20.0, 20.0], 128)
    a, b = m + delta, m - delta
    obs = [a + rng.integers(-1, 2, 128) for _ in range(5)] + [b]
    far = rng.integers(150, 256, (40, 128)).astype(float)
    desc = np.concatenate([np.array(obs), far]).astype(np.uint8)
    obs_point = np.concatenate([np.zeros(5, int), [1], np.arange(2, 42)])
    points = rng.normal(size=(42, 3))
    index = BaselineIndex.from_descriptors(
        points, obs_point, desc, BaselineOptions(index=kind, k=k)
    )
    return index, a, m


@pytest.mark.parametrize("kind", INDEXES)
def test_ratio_test_against_another_point(kind: str) -> None:
    index, a, m = _ratio_index(kind)
    # near point 0: its 5 near-duplicate observations are the nearest neighbours (a plain
    # 2nd-neighbour ratio test would reject it), point 1 is far: kept
    kp, pt = index.match((a + 2)[None].astype(np.uint8))
    assert kp.tolist() == [0] and pt.tolist() == [0]
    # equidistant to points 0 and 1: rejected
    kp, _ = index.match(m[None].astype(np.uint8))
    assert kp.size == 0
    # distances 0.75 and 1.25 |a - m| to points 0 and 1 (ratio 0.6): kept at 0.8, not at 0.5
    q = (m + 0.25 * (a - m))[None].astype(np.uint8)
    kp, pt = index.match(q, BaselineOptions(index=kind, ratio=0.8))
    assert kp.tolist() == [0] and pt.tolist() == [0]
    kp, _ = index.match(q, BaselineOptions(index=kind, ratio=0.5))
    assert kp.size == 0


@pytest.mark.parametrize("kind", INDEXES)
def test_ratio_test_when_all_neighbours_see_one_point(kind: str) -> None:
    """k = 2 < 5 observations of point 0: the search must go deeper to find point 1."""
    index, a, m = _ratio_index(kind, k=2)
    options = BaselineOptions(index=kind, k=2)
    for q in (a + 2, m + 0.25 * (a - m)):
        kp, pt = index.match(q[None].astype(np.uint8), options)
        assert kp.tolist() == [0] and pt.tolist() == [0]
    kp, _ = index.match(m[None].astype(np.uint8), options)
    assert kp.size == 0


def test_one_to_one_keeps_the_nearest_query() -> None:
    index, a, _ = _ratio_index("exact")
    q = np.stack([a + 6, a + 1, a - 3]).astype(np.uint8)
    kp, pt = index.match(q)
    assert pt.tolist() == [0]
    d = np.linalg.norm(q.astype(float) - a, axis=1)
    assert kp.tolist() == [int(np.argmin(d))] == [1]


@pytest.mark.parametrize("kind", INDEXES)
def test_save_load_round_trip_and_deterministic_build(
    scene: Scene, kind: str, tmp_path: Path
) -> None:
    options = BaselineOptions(index=kind, seed=7)
    index = BaselineIndex.build(scene.model, scene.database, scene.train, options)
    path = index.save(tmp_path / "sub" / "baseline_index.npz")
    assert path.is_file() and [p.name for p in path.parent.iterdir()] == [path.name]  # no temp
    loaded = BaselineIndex.load(path)
    assert loaded.options == options
    np.testing.assert_array_equal(loaded.points3D, index.points3D)
    np.testing.assert_array_equal(loaded.point_ids, index.point_ids)
    np.testing.assert_array_equal(loaded.obs_point, index.obs_point)
    features, _ = _query(scene)
    kp, pt = index.match(features.descriptors)
    kp2, pt2 = loaded.match(features.descriptors)
    assert kp.size > 100
    np.testing.assert_array_equal(kp, kp2)
    np.testing.assert_array_equal(pt, pt2)
    # same seed, same index byte for byte
    again = BaselineIndex.build(scene.model, scene.database, scene.train, options)
    again_path = again.save(tmp_path / "again.npz")
    with np.load(path) as z1, np.load(again_path) as z2:
        np.testing.assert_array_equal(z1["faiss_index"], z2["faiss_index"])


def test_load_missing_file_raises(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        BaselineIndex.load(tmp_path / "nothing.npz")


def test_unmatched_query_is_reported_not_raised(scene: Scene) -> None:
    options = BaselineOptions()
    index = BaselineIndex.build(scene.model, scene.database, scene.train, options)
    camera = CAMERA.to_pycolmap()
    rng = np.random.default_rng(5)
    # no keypoints at all
    empty = Features2D(np.zeros((0, 2), np.float32), np.zeros(0, np.float32),
                       np.zeros((0, 128), np.uint8))  # fmt: skip
    result = localize_baseline(index, empty, camera, options)
    assert not result.registered and result.num_matches == 0 and "matches" in result.reason
    assert result.cam_from_world_R is None and result.cam_from_world_t is None
    # descriptors unlike any in the model (other value range): ambiguous, nothing matches
    n = 500
    alien = Features2D(
        rng.uniform([0, 0], [WIDTH, HEIGHT], (n, 2)).astype(np.float32),
        np.ones(n, np.float32),
        rng.integers(150, 256, (n, 128)).astype(np.uint8),
    )
    result = localize_baseline(index, alien, camera, options)
    assert not result.registered and result.reason and result.num_matches < 12
    # right descriptors, random positions: matches but no consistent pose
    features, truth = _query(scene, n_clutter=0)
    scrambled = Features2D(
        rng.uniform([0, 0], [WIDTH, HEIGHT], (len(features), 2)).astype(np.float32),
        features.scales,
        features.descriptors,
    )
    result = localize_baseline(index, scrambled, camera, options)
    assert result.num_matches > 100
    assert not result.registered and result.reason, result
    assert result.cam_from_world_R is None


def test_options_are_checked() -> None:
    with pytest.raises(ValueError, match="index"):
        BaselineOptions(index="annoy")
    with pytest.raises(ValueError, match="ratio"):
        BaselineOptions(ratio=1.5)


HERZJESU = REPO / "results" / "herzjesu25"


def test_herzjesu25_queries() -> None:
    """Local check (CI has no results/): the 5 herzjesu25 queries from their database SIFT."""
    if not (HERZJESU / "sparse" / "model").is_dir():
        pytest.skip(f"no sparse model at {HERZJESU / 'sparse' / 'model'} (run the sparse stage)")
    from descloc.data import read_cameras, read_gt_poses, read_split
    from descloc.sfm.sift import read_database_features

    dataset = HERZJESU / "dataset"
    split = read_split(dataset / "split.csv")
    train = set(images_in(split, "train"))
    queries = sorted(images_in(split, "query"))
    assert len(queries) == 5
    cameras, gt = read_cameras(dataset / "cameras.csv"), read_gt_poses(dataset / "gt_poses.csv")
    options = BaselineOptions()
    database = HERZJESU / "sparse" / "database.db"
    index = BaselineIndex.build(HERZJESU / "sparse" / "model", database, train, options)
    features = read_database_features(database, queries)
    pos, rot = [], []
    for name in queries:
        r = localize_baseline(index, features[name], cameras[name].to_pycolmap(), options)
        assert r.registered, f"{name}: {r.reason}"
        p, a = _errors(gt[name], r.cam_from_world_R, r.cam_from_world_t)
        pos.append(p)
        rot.append(a)
        print(
            f"{name}: {p:.4f} m {a:.3f} deg, {r.num_inliers}/{r.num_matches} inliers, "
            f"match {r.seconds['match']:.2f} s, pose {r.seconds['pose']:.2f} s"
        )
    print(f"herzjesu25 median: {np.median(pos):.4f} m / {np.median(rot):.3f} deg")
    assert np.median(pos) < 0.05
    assert np.median(rot) < 0.5


def test_ransac_runs_on_one_thread_whatever_the_search_threads() -> None:
    """COLMAP's RANSAC on several threads is not repeatable on a loaded machine (a pose moved
    in its 7th digit beside two busy processes), so the baseline's RANSAC gets one thread,
    seeded from the options; ``num_threads`` is the faiss search's."""
    from descloc.localization.sfm_baseline import _estimation_options

    est = _estimation_options(BaselineOptions(num_threads=4, seed=7))
    assert est.ransac.num_threads == 1
    assert est.ransac.random_seed == 7
    assert est.estimate_focal_length is False
