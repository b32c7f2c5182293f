"""The embedded synthetic scene: geometry/depth consistency, determinism, coverage, reader, SfM."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from descloc.datasets import get_reader, write_normalized
from descloc.datasets.synthetic_scene import read
from descloc.synthetic.scene import SceneOptions, generate_scene
from descloc.utils.geometry import Pose

SMALL = SceneOptions(n_train=8, n_query=3, scanner_points=20_000)
# tiny variant for the determinism checks (three generations)
TINY = dict(
    n_train=2,
    n_query=1,
    scanner_points=5_000,
    width=160,
    height=120,
    focal=131.25,
    texels_per_m=40.0,
)


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_scene(tmp_path_factory.mktemp("synthetic") / "scene", SMALL)


def _poses(root: Path) -> dict[str, Pose]:
    df = pd.read_csv(root / "poses.csv")
    return {
        r.image: Pose.from_quat_t([r.qw, r.qx, r.qy, r.qz], [r.tx, r.ty, r.tz])
        for r in df.itertuples(index=False)
    }


def _depth(root: Path, name: str) -> np.ndarray:
    mm = cv2.imread(str(root / "depth" / name.replace(".jpg", ".png")), cv2.IMREAD_UNCHANGED)
    assert mm is not None and mm.dtype == np.uint16
    return mm.astype(np.float64) / 1000.0


def _scanner(root: Path) -> tuple[np.ndarray, np.ndarray]:
    pc = o3d.t.io.read_point_cloud(str(root / "scanner.ply"))
    return pc.point.positions.numpy(), pc.point.colors.numpy()


def _raycaster(root: Path) -> o3d.t.geometry.RaycastingScene:
    mesh = o3d.t.io.read_triangle_mesh(str(root / "mesh.ply"))
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(
        o3d.core.Tensor(mesh.vertex.positions.numpy().astype(np.float32)),
        o3d.core.Tensor(mesh.triangle.indices.numpy().astype(np.uint32)),
    )
    return rc


def test_files_and_formats(scene_dir: Path) -> None:
    meta = json.loads((scene_dir / "scene.json").read_text())
    assert (meta["width"], meta["height"]) == (640, 480)
    assert (meta["fx"], meta["fy"], meta["cx"], meta["cy"]) == (525.0, 525.0, 320.0, 240.0)
    assert meta["counts"]["train"] == 8 and meta["counts"]["query"] == 3
    header = (scene_dir / "scanner.ply").read_bytes()[:400].decode("latin-1")
    assert "binary_little_endian" in header
    assert "property float x" in header and "property uchar red" in header
    pts, cols = _scanner(scene_dir)
    assert pts.shape == (20_000, 3) and cols.dtype == np.uint8
    lo, hi = np.array(meta["extent"]["min"]), np.array(meta["extent"]["max"])
    assert np.all(pts >= lo - 1e-3) and np.all(pts <= hi + 1e-3)
    assert hi[0] - lo[0] > 25 and hi[1] - lo[1] > 15 and hi[2] > 8  # ~30 m x 20 m, facades
    img = cv2.imread(str(scene_dir / "images" / "train" / "0000.jpg"))
    assert img is not None and img.shape == (480, 640, 3)


def test_depth_agrees_with_mesh(scene_dir: Path) -> None:
    """Scanner points (on the mesh) projected with the true pose land on the rendered depth.

    Depth is z of the pixel-centre ray, stored in mm. On a plane, inverse depth is affine in
    the image, so a plane fitted to the inverse depth of the 4x4 pixel centres around a point
    predicts its depth exactly up to the 0.5 mm quantisation; 5 mm bounds that with margin.
    Points whose 4x4 neighbourhood is not one plane (depth edges, creases) are left out.
    Points behind the rendered surface must be occluded (checked by casting a ray to each
    point in mesh.ply), and points visible that way must agree with the depth map.
    """
    rc = _raycaster(scene_dir)
    pts, _ = _scanner(scene_dir)
    poses = _poses(scene_dir)
    K = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]])
    oy, ox = np.mgrid[-1:3, -1:3]
    design = np.stack([np.ones(16), ox.ravel(), oy.ravel()], axis=1)
    fit = np.linalg.pinv(design)  # (3, 16)
    fractions = []
    for name, pose in poses.items():
        depth = _depth(scene_dir, name)
        x = pose.transform(pts)
        z = x[:, 2]
        front = z > 0.3
        uv = (x[front] @ K.T)[:, :2] / z[front, None]
        zz, pp = z[front], pts[front]
        # pixel centres are at integer + 0.5
        gx, gy = uv[:, 0] - 0.5, uv[:, 1] - 0.5
        inside = (gx >= 1) & (gy >= 1) & (gx < 638) & (gy < 478)
        gx, gy, zz, pp = gx[inside], gy[inside], zz[inside], pp[inside]
        x0, y0 = np.floor(gx).astype(int), np.floor(gy).astype(int)
        nb = depth[y0[:, None] + oy.ravel(), x0[:, None] + ox.ravel()]  # (N, 16)
        inv = 1.0 / np.where(nb > 0, nb, 1.0)
        coef = inv @ fit.T  # (N, 3) inverse-depth plane
        resid_m = np.abs(inv - coef @ design.T) * nb**2  # residuals in metres of depth
        smooth = np.all(nb > 0, axis=1) & (resid_m.max(axis=1) < 0.002)
        d = 1.0 / (coef[:, 0] + coef[:, 1] * (gx - x0) + coef[:, 2] * (gy - y0))
        err = (zz - d)[smooth]
        assert len(err) > 500, name
        # independent visibility: is the first hit on the way to the point the point itself?
        centre = pose.center
        rays = np.concatenate([np.broadcast_to(centre, pp.shape), pp - centre], 1)[smooth]
        t = rc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        dist = np.linalg.norm(rays[:, 3:], axis=1)
        visible = t * dist > dist - 0.01
        agree = np.abs(err) < 0.005
        assert np.mean(agree[visible]) > 0.99, name
        assert np.mean(~visible[err > 0.02]) > 0.99, name  # behind the depth = occluded
        assert np.mean(err < -0.02) < 0.005, name  # nothing in front of the rendered surface
        assert np.median(np.abs(err[agree])) < 0.001, name
        fractions.append(np.mean(agree))
    assert np.mean(fractions) > 0.6  # most of the surface in view is visible


def test_every_image_sees_the_scene(scene_dir: Path) -> None:
    for name in _poses(scene_dir):
        depth = _depth(scene_dir, name)
        assert np.mean(depth > 0) > 0.6, name
        valid = depth[depth > 0]
        assert valid.min() > 0.5 and np.median(valid) < 25.0, name
        img = cv2.imread(str(scene_dir / "images" / name), cv2.IMREAD_GRAYSCALE)
        assert img is not None
        sift = cv2.SIFT_create()
        assert len(sift.detect(img, None)) > 500, name  # texture rich at 640x480


def test_reader(scene_dir: Path, tmp_path: Path) -> None:
    records = read(scene_dir)
    assert get_reader("synthetic") is read
    assert records.units == "m" and records.depth_scale == 0.001
    assert records.scanner == scene_dir / "scanner.ply"
    names = [r.name for r in records.images]
    assert names[:2] == ["train/0000.jpg", "train/0001.jpg"]
    assert sum(r.split == "train" for r in records.images) == 8
    assert [r.name for r in records.images if r.split == "query"] == [
        "query/0000.jpg",
        "query/0001.jpg",
        "query/0002.jpg",
    ]
    poses = _poses(scene_dir)
    rc = _raycaster(scene_dir)
    for r in records.images:
        assert r.source == scene_dir / "images" / r.name and r.source.is_file()
        assert r.depth == scene_dir / "depth" / r.name.replace(".jpg", ".png")
        assert r.depth.is_file()
        assert r.camera is not None and r.camera.model == "PINHOLE"
        assert (r.camera.width, r.camera.height) == (640, 480)
        assert r.camera.params == (525.0, 525.0, 320.0, 240.0)
        pose = r.cam_from_world
        assert pose is not None
        np.testing.assert_allclose(pose.R, poses[r.name].R, atol=1e-9)
        np.testing.assert_allclose(pose.t, poses[r.name].t, atol=1e-9)
        # designed trajectories: inside the corner, at eye height, looking at the facades
        c, v = pose.center, pose.viewing_direction
        assert 4.0 < c[0] < 30.0 and 4.0 < c[1] < 20.0 and 0.8 < c[2] < 3.0, r.name
        vh = v[:2] / np.linalg.norm(v[:2])  # within 50 degrees of facing facade A or B
        assert vh[0] < 0.4 and vh[1] < 0.4 and max(-vh[0], -vh[1]) > np.cos(np.radians(50))
        assert -0.1 < v[2] < 0.35, r.name  # level to slightly upwards
        ray = np.concatenate([c, v])[None].astype(np.float32)
        t = float(rc.cast_rays(o3d.core.Tensor(ray))["t_hit"].numpy()[0])
        hit = c + t * v
        assert t < 20.0 and min(hit[0], hit[1]) < 4.5 and hit[2] > 0.5, r.name  # a facade
    train = [r.cam_from_world.center for r in records.images if r.split == "train"]
    query = [r.cam_from_world.center for r in records.images if r.split == "query"]
    assert abs(np.mean([c[2] for c in train]) - np.mean([c[2] for c in query])) > 0.1
    out = write_normalized(tmp_path / "norm", name="synthetic", fmt="synthetic", records=records)
    assert (out / "gt_poses.csv").is_file() and (out / "cameras.csv").is_file()


def test_reader_missing_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="scene.json"):
        read(tmp_path)
    (tmp_path / "scene.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="poses.csv"):
        read(tmp_path)


def test_determinism(tmp_path: Path) -> None:
    a = generate_scene(tmp_path / "a", SceneOptions(seed=3, **TINY))
    b = generate_scene(tmp_path / "b", SceneOptions(seed=3, **TINY))
    c = generate_scene(tmp_path / "c", SceneOptions(seed=4, **TINY))
    pa, pb = pd.read_csv(a / "poses.csv"), pd.read_csv(b / "poses.csv")
    pd.testing.assert_frame_equal(pa, pb)
    for name in pa.image:
        ia = cv2.imread(str(a / "images" / name)).astype(int)
        ib = cv2.imread(str(b / "images" / name)).astype(int)
        assert np.abs(ia - ib).max() <= 1, name
        np.testing.assert_array_equal(_depth(a, name), _depth(b, name))
        ic = cv2.imread(str(c / "images" / name)).astype(int)
        assert np.abs(ia - ic).mean() > 10, name
    (xa, ca), (xb, cb) = _scanner(a), _scanner(b)
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(ca, cb)
    # a different seed gives different textures: compare colours of nearby scanner points
    xc, cc = _scanner(c)
    dist, idx = cKDTree(xa).query(xc)
    near = dist < 0.05
    assert near.sum() > 100
    diff = np.abs(cc[near].astype(int) - ca[idx[near]].astype(int)).mean()
    same = np.abs(ca.astype(int) - cb.astype(int)).mean()
    assert diff > 15 and same == 0


@pytest.mark.slow
def test_sfm_registers_default_scene(tmp_path: Path) -> None:
    from descloc.sfm.incremental import SparseOptions, reconstruct_sparse

    t0 = time.perf_counter()
    root = generate_scene(tmp_path / "scene", SceneOptions())
    t1 = time.perf_counter()
    records = read(root)
    assert len(records.images) == 90
    names = [r.name for r in records.images]
    cameras = {r.name: r.camera for r in records.images if r.camera is not None}
    # COLMAP finds ~6k SIFT features per image here with the default 8192 (SfM 5.3 min on
    # 2 cores, 90/90 registered); 2048 (~2.5k features with orientations) takes 2.9 min
    rec = reconstruct_sparse(
        root / "images",
        tmp_path / "sfm",
        image_names=names,
        cameras=cameras,
        options=SparseOptions(max_num_features=2048),
    )
    t2 = time.perf_counter()
    registered = {img.name for img in rec.images.values() if img.has_pose}
    print(
        f"\ngeneration {t1 - t0:.1f} s, SfM {t2 - t1:.1f} s, "
        f"registered {len(registered)}/{len(names)}, {rec.num_points3D()} points"
    )
    assert len(registered) >= 0.95 * len(names)
    assert sum(n.startswith("query/") for n in registered) >= 0.9 * 18


def test_invalid_options(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="seed"):
        generate_scene(tmp_path / "x", SceneOptions(seed=-1))
    with pytest.raises(ValueError, match="n_train"):
        generate_scene(tmp_path / "x", SceneOptions(n_train=0))
    assert not (tmp_path / "x").exists()
