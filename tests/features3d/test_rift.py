"""Tests for the port of PCL's RIFT descriptor, with PCL's conformance value."""

from __future__ import annotations

import numpy as np

from descloc.features3d.rift import rift_descriptors

RIFT_EXPECTED_220 = np.array(
    [0.0052, 0.0349, 0.0647, 0.0881, 0.0042, 0.0131, 0.0346, 0.0030]
    + [0.0076, 0.0218, 0.0463, 0.0030, 0.0087, 0.0288, 0.0920, 0.0472]
    + [0.0211, 0.0420, 0.0726, 0.0669, 0.0090, 0.0901, 0.1274, 0.2185]
    + [0.0147, 0.1222, 0.3568, 0.4348, 0.0149, 0.0806, 0.2787, 0.6864]
)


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
