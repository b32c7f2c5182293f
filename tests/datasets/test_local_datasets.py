"""The readers on real, publicly released data sets with ground truth (read-only, beside the
project at ``../shared/data`` or at ``$DESCLOC_DATA_ROOT``); skipped where absent.

The checks are chosen so that a wrong convention fails them: SIFT matches between neighbouring
views must satisfy the epipolar geometry of the ground-truth poses and intrinsics (a
transposed rotation, an inverted pose or a wrong K leaves tens to hundreds of pixels of
epipolar error; the right reading leaves well under a pixel), the optical axes converge on
the object in front of every camera, and the cameras' "image down" axes agree.
"""

from __future__ import annotations

import copy
from pathlib import Path

import cv2
import numpy as np
import pytest

from descloc.data import DatasetRecords, ImageRecord
from descloc.datasets import middlebury, strecha
from descloc.utils.geometry import Pose, project

REPO = Path(__file__).resolve().parents[2]


def dataset(data_root: Path, rel: str) -> Path:
    p = data_root / rel
    if not p.is_dir():
        pytest.skip(f"{rel} not found at {p}: the real datasets live in ../shared/data")
    return p


@pytest.fixture(scope="module")
def herzjesu(data_root: Path) -> DatasetRecords:
    return strecha.read(dataset(data_root, "strecha/Herz-Jesus-P25"))


@pytest.fixture(scope="module")
def temple(data_root: Path) -> DatasetRecords:
    return middlebury.read(dataset(data_root, "middlebury/templeRing"))


# --- helpers ----------------------------------------------------------------------------------


def K_of(r: ImageRecord) -> np.ndarray:
    assert r.camera is not None and r.camera.model == "PINHOLE"
    fx, fy, cx, cy = r.camera.params
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def poses(recs: DatasetRecords) -> list[Pose]:
    out = [r.cam_from_world for r in recs.images]
    assert all(p is not None for p in out)
    return out  # type: ignore[return-value]


def axes_convergence_point(ps: list[Pose]) -> np.ndarray:
    """The point closest (least squares) to every optical axis."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for p in ps:
        v = p.viewing_direction
        P = np.eye(3) - np.outer(v, v)
        A += P
        b += P @ p.center
    return np.linalg.solve(A, b)


def nearest_view(recs: DatasetRecords, i: int) -> int:
    V = np.array([p.viewing_direction for p in poses(recs)])
    score = V @ V[i]
    score[i] = -np.inf
    return int(np.argmax(score))


def sift_matches(a: Path, b: Path, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Ratio-test SIFT matches, in full-resolution COLMAP pixel coordinates."""
    sift = cv2.SIFT_create(nfeatures=3000)
    feats = []
    for p in (a, b):
        im = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        assert im is not None, p
        if scale != 1.0:
            im = cv2.resize(im, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        feats.append(sift.detectAndCompute(im, None))
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(feats[0][1], feats[1][1], k=2)
    good = [m for m, n in knn if m.distance < 0.8 * n.distance]
    # OpenCV puts integer coordinates at pixel centres; COLMAP at +0.5
    x1 = np.array([feats[0][0][m.queryIdx].pt for m in good]) + 0.5
    x2 = np.array([feats[1][0][m.trainIdx].pt for m in good]) + 0.5
    return x1 / scale, x2 / scale


def epipolar_errors(r1: ImageRecord, r2: ImageRecord, scale: float) -> np.ndarray:
    """Per match, the larger of the two point-to-epipolar-line distances (pixels)."""
    x1, x2 = sift_matches(r1.source, r2.source, scale)
    assert len(x1) >= 30, f"too few matches between {r1.name} and {r2.name}"
    P1, P2 = r1.cam_from_world, r2.cam_from_world
    assert P1 is not None and P2 is not None
    R = P2.R @ P1.R.T
    t = P2.t - R @ P1.t
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    F = np.linalg.inv(K_of(r2)).T @ tx @ R @ np.linalg.inv(K_of(r1))
    h1, h2 = np.c_[x1, np.ones(len(x1))], np.c_[x2, np.ones(len(x2))]
    l2, l1 = h1 @ F.T, h2 @ F
    d = np.abs((h2 * l2).sum(1))
    return np.maximum(d / np.hypot(l2[:, 0], l2[:, 1]), d / np.hypot(l1[:, 0], l1[:, 1]))


def transposed(r: ImageRecord) -> ImageRecord:
    """The record read with the rotation convention the wrong way round (same centre)."""
    w = copy.copy(r)
    assert r.cam_from_world is not None
    w.cam_from_world = Pose.from_center(r.cam_from_world.R.T, r.cam_from_world.center)
    return w


# --- Strecha Herz-Jesus-P25 ------------------------------------------------------------------


def test_herzjesu_records(herzjesu):
    assert herzjesu.units == "m"
    assert [r.name for r in herzjesu.images] == [f"{k:04d}.jpg" for k in range(25)]
    for r in herzjesu.images:
        assert r.split is None and r.cam_from_world is not None and r.camera is not None
        assert (r.camera.width, r.camera.height) == (3072, 2048)
        # images/K.txt (2759.48 2764.16 1520.69 1006.81) plus COLMAP's half pixel
        np.testing.assert_allclose(r.camera.params, (2759.48, 2764.16, 1521.19, 1007.31), atol=1e-9)
        np.testing.assert_allclose(r.cam_from_world.R @ r.cam_from_world.R.T, np.eye(3), atol=1e-12)


def test_herzjesu_optical_axes_converge_in_front(herzjesu):
    ps = poses(herzjesu)
    X = axes_convergence_point(ps)
    for r, p in zip(herzjesu.images, ps, strict=True):
        (uv,), (z,) = project(K_of(r), p, X[None])
        assert 5.0 < z < 40.0, (r.name, z)  # the facade is metres to tens of metres away
        assert 0 <= uv[0] <= 3072 and 0 <= uv[1] <= 2048, (r.name, uv)
        # every axis points at it within 15 degrees (at most 12.4 here; the transposed
        # reading gives up to 25)
        to_x = (X - p.center) / np.linalg.norm(X - p.center)
        angle = np.degrees(np.arccos(np.clip(to_x @ p.viewing_direction, -1, 1)))
        assert angle < 15.0, (r.name, angle)


def test_herzjesu_cameras_upright_and_on_a_path(herzjesu):
    ps = poses(herzjesu)
    down = np.array([p.R[1] for p in ps])  # image y axis in world coordinates
    mean_down = down.mean(0) / np.linalg.norm(down.mean(0))
    # all images upright in the same world frame (the transposed reading scatters them by
    # up to 60 degrees)
    assert np.degrees(np.arccos(np.clip(down @ mean_down, -1, 1))).max() < 15.0
    C = np.array([p.center for p in ps])
    heights = C @ mean_down
    assert np.ptp(heights) < 2.0  # hand-held at about the same height
    steps = np.linalg.norm(np.diff(C, axis=0), axis=1)
    # consecutive views are a few metres apart, except one jump between two sweeps
    assert np.sum(steps > 6.0) <= 1 and steps.min() > 0.5
    V = np.array([p.viewing_direction for p in ps])
    turn = np.degrees(np.arccos(np.clip((V[1:] * V[:-1]).sum(1), -1, 1)))
    assert np.sum(turn > 25.0) <= 1


@pytest.mark.slow
def test_herzjesu_epipolar_geometry(herzjesu):
    for i in range(0, 25, 4):
        j = nearest_view(herzjesu, i)
        e = epipolar_errors(herzjesu.images[i], herzjesu.images[j], scale=0.25)
        assert np.median(e) < 2.0, (i, j, np.median(e))
        assert np.mean(e < 8.0) > 0.6, (i, j)
    # the check has teeth: the transposed rotation convention fails it by far
    e = epipolar_errors(transposed(herzjesu.images[0]), transposed(herzjesu.images[1]), 0.25)
    assert np.median(e) > 20.0


# --- Middlebury templeRing --------------------------------------------------------------------


def bbox_corners(recs: DatasetRecords) -> np.ndarray:
    lo, hi = np.array(recs.extra["bounding_box"])
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def test_temple_records(temple):
    assert temple.units == "m"
    assert len(temple.images) == 47
    assert [r.name for r in temple.images] == [f"templeR{k:04d}.png" for k in range(1, 48)]
    np.testing.assert_allclose(
        temple.extra["bounding_box"],
        [[-0.023121, -0.038009, -0.091940], [0.078626, 0.121636, -0.017395]],
        atol=1e-12,
    )
    for r in temple.images:
        assert r.camera is not None and (r.camera.width, r.camera.height) == (640, 480)
        # par file (302.32, 246.87) with integer pixel centres -> COLMAP's +0.5
        np.testing.assert_allclose(r.camera.params[2:], (302.82, 247.37), atol=1e-9)
        np.testing.assert_allclose(r.camera.params[:2], (1520.4, 1525.9), atol=1e-9)


def test_temple_bounding_box_projects_inside_every_image(temple):
    corners = bbox_corners(temple)
    for r in temple.images:
        assert r.cam_from_world is not None
        uv, z = project(K_of(r), r.cam_from_world, corners)
        assert np.all(z > 0), r.name
        assert np.all((uv >= 0) & (uv <= [640, 480])), (r.name, uv)
    # the transposed reading puts the box outside almost every image
    inside = 0
    for r in temple.images:
        uv, z = project(K_of(r), transposed(r).cam_from_world, corners)
        inside += bool(np.all(z > 0) and np.all((uv >= 0) & (uv <= [640, 480])))
    assert inside <= 5


def test_temple_cameras_on_a_ring_around_the_object(temple):
    centre = np.array(temple.extra["bounding_box"]).mean(0)
    ps = poses(temple)
    C = np.array([p.center for p in ps])
    d = np.linalg.norm(C - centre, axis=1)
    assert np.std(d) / np.mean(d) < 0.05  # a sphere of radius about 0.57 m
    X = axes_convergence_point(ps)
    assert np.linalg.norm(X - centre) < 0.05  # the axes meet at the object


@pytest.mark.slow
def test_temple_epipolar_geometry(temple):
    # every third view, including the ones the README says were turned by 180 degrees
    for i in range(0, 47, 3):
        j = nearest_view(temple, i)
        e = epipolar_errors(temple.images[i], temple.images[j], scale=1.0)
        assert np.median(e) < 1.0, (temple.images[i].name, temple.images[j].name, np.median(e))
        assert np.mean(e < 3.0) > 0.6
    e = epipolar_errors(transposed(temple.images[2]), transposed(temple.images[3]), 1.0)
    assert np.median(e) > 10.0
