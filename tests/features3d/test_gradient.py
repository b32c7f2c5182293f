"""Tests for the port of PCL's intensity gradient and PCL's RGB intensity."""

from __future__ import annotations

import numpy as np
import pytest
from fixtures.feature_clouds import textured_corner

from descloc.features3d.gradient import intensity_from_rgb, intensity_gradient
from descloc.pointcloud.filters import median_spacing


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


def test_gradient_at_a_subset_equals_the_full_computation() -> None:
    corner = textured_corner()
    inten = intensity_from_rgb(corner.colors) / np.float32(255)
    h = median_spacing(corner.points)
    full = intensity_gradient(corner.points, None, inten, radius=3 * h)
    at = np.arange(0, len(corner), 97)
    part = intensity_gradient(corner.points, None, inten, radius=3 * h, at=at)
    np.testing.assert_allclose(part[at], full[at], rtol=1e-9, atol=1e-12)
    others = np.setdiff1d(np.arange(len(corner)), at)
    assert np.isnan(part[others]).all()
