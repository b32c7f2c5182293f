"""Tests for the port of PCL's 3D SIFT keypoints, with PCL's conformance values."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from descloc.features3d.sift3d import Sift3DOptions, sift3d_keypoints

REPO = Path(__file__).resolve().parents[2]

SIFT_EXPECTED_5 = np.array(
    [
        [-0.9425, -0.6381, 1.6445, 0.0794],
        [-0.5083, -0.5587, 1.8519, 0.0500],
        [1.0265, 0.0500, 1.7154, 0.1000],
        [0.3005, -0.3007, 1.9526, 0.2000],
        [-0.1002, -0.1002, 1.9933, 0.3175],
    ]
)


def _cturtle() -> tuple[np.ndarray, np.ndarray]:
    """Load PCL's cturtle.pcd from the shared data, or skip."""
    env = os.environ.get("DESCLOC_DATA_ROOT")
    root = Path(env) if env else REPO.parent / "shared" / "data"
    path = root / "pcl" / "cturtle.pcd"
    if not path.is_file():
        pytest.skip(f"cturtle.pcd not found at {path}: the real data lives in ../shared/data")
    return _read_pcd_xyzi(path)


def _read_pcd_xyzi(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A PCD's (N,3) float32 xyz and (N,) float32 intensity, read with open3d."""
    import open3d as o3d

    pc = o3d.t.io.read_point_cloud(str(path))
    xyz = pc.point.positions.numpy().astype(np.float32)
    if "intensity" not in pc.point:
        raise ValueError(f"{path}: no intensity field")
    inten = pc.point.intensity.numpy().reshape(-1).astype(np.float32)
    return xyz, inten


def test_sift3d_cturtle_169() -> None:
    xyz, inten = _cturtle()
    assert xyz.shape == (167198, 3) and inten.shape == (167198,)
    opts = Sift3DOptions(min_scale=0.02, n_octaves=5, n_scales_per_octave=3, min_contrast=0.03)
    pos, scales = sift3d_keypoints(xyz, inten, opts)
    assert pos.shape == (169, 3) and scales.shape == (169,)


def test_sift3d_cturtle_5_keypoints() -> None:
    xyz, inten = _cturtle()
    opts = Sift3DOptions(min_scale=0.05, n_octaves=5, n_scales_per_octave=3, min_contrast=0.06)
    pos, scales = sift3d_keypoints(xyz, inten, opts)
    got = np.column_stack([pos, scales])
    assert got.shape == (5, 4)
    np.testing.assert_allclose(got, SIFT_EXPECTED_5, atol=1e-4, rtol=0)


def test_sift3d_rejects_bad_options_and_small_cloud() -> None:
    with pytest.raises(ValueError):
        sift3d_keypoints(np.zeros((30, 3)), np.zeros(30), Sift3DOptions(min_scale=0.0))
    with pytest.raises(ValueError):
        sift3d_keypoints(
            np.zeros((30, 3)), np.zeros(30), Sift3DOptions(min_scale=1, min_contrast=-1)
        )
    pos, sc = sift3d_keypoints(np.zeros((10, 3)), np.zeros(10), Sift3DOptions(min_scale=0.1))
    assert pos.shape == (0, 3) and sc.shape == (0,)


def test_sift3d_finds_isolated_blob() -> None:
    g = np.arange(-1.0, 1.0 + 1e-9, 0.01)
    xx, yy = np.meshgrid(g, g)
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    inten = np.exp(-(pts[:, 0] ** 2 + pts[:, 1] ** 2) / (2 * 0.03**2))
    opts = Sift3DOptions(min_scale=0.02, n_octaves=2, n_scales_per_octave=3, min_contrast=0.01)
    pos, scales = sift3d_keypoints(pts, inten, opts)
    assert len(pos) >= 1
    assert np.linalg.norm(pos[:, :2], axis=1).min() < 0.03
    assert (scales > 0).all()
