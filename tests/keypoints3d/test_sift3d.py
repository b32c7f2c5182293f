"""Tests for the PCL ports: 3D SIFT, intensity gradient and RIFT, with PCL's conformance values."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from descloc.keypoints3d.sift3d import (
    Sift3DOptions,
    intensity_from_rgb,
    intensity_gradient,
    read_pcd_xyzi,
    rift_descriptors,
    sift3d_keypoints,
)

REPO = Path(__file__).resolve().parents[2]

RIFT_EXPECTED_220 = np.array(
    [0.0052, 0.0349, 0.0647, 0.0881, 0.0042, 0.0131, 0.0346, 0.0030]
    + [0.0076, 0.0218, 0.0463, 0.0030, 0.0087, 0.0288, 0.0920, 0.0472]
    + [0.0211, 0.0420, 0.0726, 0.0669, 0.0090, 0.0901, 0.1274, 0.2185]
    + [0.0147, 0.1222, 0.3568, 0.4348, 0.0149, 0.0806, 0.2787, 0.6864]
)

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
    return read_pcd_xyzi(path)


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


def _hemisphere() -> tuple[np.ndarray, np.ndarray]:
    """PCL's RIFT test cloud (x fastest, then y) and its analytic tangential gradient."""
    yy, xx = np.meshgrid(np.arange(-10.0, 11.0), np.arange(-10.0, 11.0), indexing="ij")
    x, y = xx.ravel(), yy.ravel()
    z = np.sqrt(400.0 - x**2 - y**2)
    pts = np.column_stack([x, y, z])
    e1 = np.exp(((x + 5) ** 2 + (y - 5) ** 2) / 8)
    e2 = np.exp(((x - 3) ** 2 + (y + 2) ** 2) / 50)
    t = np.column_stack(
        [-(x + 5) / 4 / e1 - (x - 3) / 25 / e2, -(y - 5) / 4 / e1 - (y + 2) / 25 / e2]
    )
    t = np.column_stack([t, np.zeros_like(x)])
    n = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    grads = t - n * np.einsum("ij,ij->i", n, t)[:, None]
    return pts, grads


def test_rift_hemisphere_conformance() -> None:
    pts, grads = _hemisphere()
    assert np.allclose(pts[220], [0.0, 0.0, 20.0])
    desc = rift_descriptors(pts, grads, np.array([220]), radius=10.0)
    assert desc.shape == (1, 32)
    np.testing.assert_allclose(desc[0], RIFT_EXPECTED_220, atol=1e-4, rtol=0)
    # positions give the same result as indices
    by_pos = rift_descriptors(pts, grads, pts[[220]], radius=10.0)
    np.testing.assert_allclose(by_pos, desc, atol=1e-12)


def test_rift_unit_norm_all_points() -> None:
    pts, grads = _hemisphere()
    desc = rift_descriptors(pts, grads, np.arange(len(pts)), radius=5.0)
    assert desc.shape == (len(pts), 32)
    np.testing.assert_allclose(np.linalg.norm(desc, axis=1), 1.0, atol=1e-9)


def test_intensity_from_rgb() -> None:
    rgb = np.array([[255, 255, 255], [0, 0, 0], [100, 50, 10], [255, 0, 0]], dtype=np.uint8)
    got = intensity_from_rgb(rgb)
    c = rgb.astype(float)
    expected = (299 * c[:, 0] + 587 * c[:, 1] + 114 * c[:, 2]) / 1000
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert got.dtype == np.float32


@pytest.mark.parametrize("given_normals", [True, False])
def test_intensity_gradient_linear_ramp_on_plane(given_normals: bool) -> None:
    rng = np.random.default_rng(0)
    uv = rng.uniform(-1, 1, size=(2000, 2))
    # a tilted plane through the origin, normal n
    n = np.array([1.0, 2.0, 2.0]) / 3.0
    e1 = np.array([2.0, -1.0, 0.0]) / np.sqrt(5.0)
    e2 = np.cross(n, e1)
    pts = uv[:, :1] * e1 + uv[:, 1:] * e2
    ramp = np.array([0.3, -0.7, 1.1])
    inten = pts @ ramp + 5.0
    normals = np.tile(n, (len(pts), 1)) if given_normals else None
    g = intensity_gradient(pts, normals, inten, radius=0.15)
    tangential = ramp - n * (n @ ramp)
    inner = np.abs(uv).max(axis=1) < 0.8
    assert np.isfinite(g[inner]).all()
    np.testing.assert_allclose(g[inner], np.tile(tangential, (inner.sum(), 1)), atol=1e-6)


def test_intensity_gradient_nan_when_isolated() -> None:
    pts = np.array([[0.0, 0, 0], [0.01, 0, 0], [5.0, 5, 5], [5.01, 5, 5], [5.0, 5.01, 5]])
    g = intensity_gradient(pts, None, np.arange(5.0), radius=0.1)
    assert np.isnan(g[:2]).all()
    assert np.isfinite(g[2:]).all()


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
