"""The embedded synthetic scene: files and formats, reader, determinism, options, SfM."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pandas as pd
import pytest
from fixtures.synthetic_files import mesh_raycaster, read_depth, read_poses, read_scanner
from scipy.spatial import cKDTree

from descloc.datasets import get_reader, write_normalized
from descloc.datasets.synthetic_scene import read
from descloc.synthetic.scene import SceneOptions, generate_scene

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


def test_files_and_formats(scene_dir: Path) -> None:
    meta = json.loads((scene_dir / "scene.json").read_text())
    assert (meta["width"], meta["height"]) == (640, 480)
    assert (meta["fx"], meta["fy"], meta["cx"], meta["cy"]) == (525.0, 525.0, 320.0, 240.0)
    assert meta["counts"]["train"] == 8 and meta["counts"]["query"] == 3
    header = (scene_dir / "scanner.ply").read_bytes()[:400].decode("latin-1")
    assert "binary_little_endian" in header
    assert "property float x" in header and "property uchar red" in header
    pts, cols = read_scanner(scene_dir)
    assert pts.shape == (20_000, 3) and cols.dtype == np.uint8
    lo, hi = np.array(meta["extent"]["min"]), np.array(meta["extent"]["max"])
    assert np.all(pts >= lo - 1e-3) and np.all(pts <= hi + 1e-3)
    assert hi[0] - lo[0] > 25 and hi[1] - lo[1] > 15 and hi[2] > 8  # ~30 m x 20 m, facades
    img = cv2.imread(str(scene_dir / "images" / "train" / "0000.jpg"))
    assert img is not None and img.shape == (480, 640, 3)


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
    poses = read_poses(scene_dir)
    rc = mesh_raycaster(scene_dir)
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


@pytest.mark.slow
def test_determinism(tmp_path: Path) -> None:
    """The same seed gives the same files, whatever the number of rendering threads."""
    a = generate_scene(tmp_path / "a", SceneOptions(seed=3, **TINY))
    b = generate_scene(tmp_path / "b", SceneOptions(seed=3, **TINY), threads=2)
    c = generate_scene(tmp_path / "c", SceneOptions(seed=4, **TINY))
    pa, pb = pd.read_csv(a / "poses.csv"), pd.read_csv(b / "poses.csv")
    pd.testing.assert_frame_equal(pa, pb)
    for name in pa.image:
        ia = cv2.imread(str(a / "images" / name)).astype(int)
        ib = cv2.imread(str(b / "images" / name)).astype(int)
        assert np.abs(ia - ib).max() <= 1, name
        np.testing.assert_array_equal(read_depth(a, name), read_depth(b, name))
        ic = cv2.imread(str(c / "images" / name)).astype(int)
        assert np.abs(ia - ic).mean() > 10, name
    (xa, ca), (xb, cb) = read_scanner(a), read_scanner(b)
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(ca, cb)
    # a different seed gives different textures: compare colours of nearby scanner points
    xc, cc = read_scanner(c)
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
    # the default scene's images (the scan, drawn from its own seed, is not SfM's input)
    root = generate_scene(tmp_path / "scene", SceneOptions(scanner_points=20_000), threads=2)
    t1 = time.perf_counter()
    records = read(root)
    assert len(records.images) == 90
    names = [r.name for r in records.images]
    cameras = {r.name: r.camera for r in records.images if r.camera is not None}
    # 1024 SIFT features per image rather than COLMAP's default 8192 keep the SfM short; 90/90
    # register as with 2048 and 8192 (timings in docs/performance.md)
    rec = reconstruct_sparse(
        root / "images",
        tmp_path / "sfm",
        image_names=names,
        cameras=cameras,
        options=SparseOptions(max_num_features=1024),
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
