"""The CPU stereo backend's depth and normal maps, on a small synthetic scene with an exact
(ground-truth) sparse model, against the scene's ground-truth depth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest

from descloc.mvs.colmap_io import read_array
from descloc.mvs.views import workspace_views

pytestmark = pytest.mark.slow  # runs the workflow, a reconstruction or a rendering


def _gt_depth(scene: Path, name: str) -> np.ndarray:
    """Ground-truth depth in COLMAP's MVS pixel convention: pixel (row, col) holds the depth
    along the ray through image point (col, row), half a pixel up-left of the pixel centre the
    synthetic depth is rendered at; inverse depth is interpolated where the four neighbours
    agree (planes: exact), else the nearest is taken."""
    z = cv2.imread(str(scene / "depth" / name.replace(".jpg", ".png")), cv2.IMREAD_UNCHANGED)
    z = z.astype(np.float32) / 1000.0
    inv = np.where(z > 0, 1.0 / np.maximum(z, 1e-6), 0.0).astype(np.float32)
    h, w = z.shape
    mx, my = np.meshgrid(np.arange(w, dtype=np.float32) - 0.5, np.arange(h, dtype=np.float32) - 0.5)
    near = cv2.remap(inv, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    lin = cv2.remap(inv, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inv2 = np.where(np.abs(lin - near) < 0.01 * near, lin, near)
    return np.where(inv2 > 0, 1.0 / np.maximum(inv2, 1e-9), 0.0)


def _gt_normals(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame unit normals (towards the camera) of a depth map in COLMAP's MVS pixel
    convention by central differences; NaN where the neighbourhood is not one smooth surface."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    X = np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], -1)
    du = np.full_like(X, np.nan)
    dv = np.full_like(X, np.nan)
    du[:, 1:-1] = X[:, 2:] - X[:, :-2]
    dv[1:-1] = X[2:] - X[:-2]
    n = np.cross(du, dv)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n *= -np.sign((n * X).sum(-1, keepdims=True))
    smooth = np.zeros((h, w), bool)
    smooth[2:-2, 2:-2] = True
    for dy in (-2, 0, 2):
        for dx in (-2, 0, 2):
            shifted = np.roll(depth, (dy, dx), axis=(0, 1))
            smooth &= np.abs(shifted - depth) < 0.03 * depth
    n[~smooth] = np.nan
    return n


def test_stereo_writes_every_map(street_mvs: dict) -> None:
    ws = street_mvs["workspace"]
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    expected = {rec.image(i).name for i in rec.reg_image_ids()}
    assert set(street_mvs["names"]) == expected
    for name in expected:
        cam = rec.camera(rec.find_image_with_name(name).camera_id)
        for kind in ("photometric", "geometric"):
            d = read_array(ws / "stereo" / "depth_maps" / f"{name}.{kind}.bin")
            n = read_array(ws / "stereo" / "normal_maps" / f"{name}.{kind}.bin")
            assert d.shape == (cam.height, cam.width)
            assert n.shape == (cam.height, cam.width, 3)
            assert np.all(np.isfinite(d)) and np.all(d >= 0)


def test_depth_maps_match_ground_truth(street_mvs: dict) -> None:
    """Geometric maps: median relative error below 0.3% (2.4 cm at the facades' 8 m; a 0.1
    pixel matching error at these baselines is 0.05-0.2%, a map of wrong matches is > 1%),
    under 2% of pixels off by more than 5%, and a third of the pixels with ground truth
    covered on average (the views at the ends of the path share little)."""
    scene, ws = street_mvs["scene"], street_mvs["workspace"]
    fractions, medians, gross = [], [], []
    for name in street_mvs["names"]:
        gt = _gt_depth(scene, name)
        d = read_array(ws / "stereo" / "depth_maps" / f"{name}.geometric.bin")
        both = (d > 0) & (gt > 0)
        assert ((d > 0) & (gt == 0)).mean() < 0.01  # hardly anything on the sky
        if both.sum() < 100:
            fractions.append(0.0)
            continue
        rel = np.abs(d[both] - gt[both]) / gt[both]
        fractions.append(both.sum() / (gt > 0).sum())
        medians.append(np.median(rel))
        gross.append(np.mean(rel > 0.05))
    assert np.mean(fractions) >= 0.33, fractions
    assert np.median(medians) < 0.003, medians
    assert np.max(medians) < 0.006, medians
    assert np.mean(gross) < 0.02, gross


def test_normals_point_towards_the_camera(street_mvs: dict) -> None:
    ws = street_mvs["workspace"]
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    angles = []
    for view in workspace_views(rec):
        d = read_array(ws / "stereo" / "depth_maps" / f"{view.name}.geometric.bin")
        n = read_array(ws / "stereo" / "normal_maps" / f"{view.name}.geometric.bin")
        valid = d > 0
        assert np.all(n[~valid] == 0)
        nv = n[valid]
        np.testing.assert_allclose(np.linalg.norm(nv, axis=1), 1.0, atol=1e-4)
        h, w = d.shape
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        Kinv = np.linalg.inv(view.K)
        rays = np.stack(
            [Kinv[0, 0] * u + Kinv[0, 2], Kinv[1, 1] * v + Kinv[1, 2], np.ones_like(d)], -1
        )[valid]
        assert np.all((nv * rays).sum(1) < 0)  # towards the camera
        gt = _gt_normals(_gt_depth(street_mvs["scene"], view.name), view.K)[valid]
        ok = np.isfinite(gt).all(1)
        cos = np.clip((gt[ok] * nv[ok]).sum(1), -1, 1)
        angles.append(np.degrees(np.arccos(cos)))
    angles = np.concatenate(angles)
    # fusion merges pixels whose normals agree within 10 degrees by default
    assert np.median(angles) < 6.0
    assert np.mean(angles < 15.0) > 0.8
