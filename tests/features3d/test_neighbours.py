"""The radius neighbourhoods of the PCL ports: FLANN's strict float32 test in the sorted padded
and the CSR layouts, scipy's ball in the padded layout, and the chunking."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from descloc.features3d import neighbours
from descloc.features3d.neighbours import (
    RadiusSearch,
    ball_neighbourhoods,
    flann_radius_sq,
    padded_chunks,
    sorted_neighbourhoods,
)

F32 = np.float32


def _flann_sets(pts: np.ndarray, radius: float) -> list[set[int]]:
    """Brute force: float32 squared distance strictly below float32(r) squared in float32."""
    diff = pts[:, None, :] - pts[None, :, :]
    d2 = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] + diff[..., 2] * diff[..., 2]
    return [set(np.flatnonzero(row).tolist()) for row in d2 < F32(radius) * F32(radius)]


def _cloud(n: int = 600, seed: int = 0) -> np.ndarray:
    # a 0.1 grid puts many pairs at the radius 0.1 (decided by the float32 test), and random
    # points
    rng = np.random.default_rng(seed)
    g = np.arange(6, dtype=np.float64) * 0.1
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.vstack([grid, rng.random((n - grid.shape[0], 3)) * 0.6]).astype(F32)


def test_radius_search_is_strict_like_flann() -> None:
    pts = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.4999, 0]], dtype=F32)
    search = RadiusSearch(pts)
    (g,) = list(search.groups(pts, 0.5))
    rows = g.rows()
    got = {int(g.idx[r]): sorted(search.order[g.j[rows == r]].tolist()) for r in range(3)}
    assert got == {0: [0, 2], 1: [1], 2: [0, 2]}


def test_flann_radius_sq_is_the_float32_square() -> None:
    rng = np.random.default_rng(1)
    for r in np.concatenate([rng.random(2000) * 10.0 ** rng.integers(-6, 6, 2000), [0.1, 1.0]]):
        got = flann_radius_sq(float(r))
        assert got.dtype == F32 and got == F32(r) * F32(r)


@pytest.mark.parametrize("small_chunks", [False, True])
def test_both_flann_layouts_give_flanns_neighbours(
    small_chunks: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    if small_chunks:
        monkeypatch.setattr(neighbours, "PADDED_CHUNK_ENTRIES", 500)
        monkeypatch.setattr(neighbours, "PAIR_CHUNK_ENTRIES", 300)
    pts = _cloud()
    radius = 0.1
    want = _flann_sets(pts, radius)
    assert sum(len(w) for w in want) > 3 * len(pts)  # not only the points themselves
    tree = cKDTree(pts.astype(np.float64))
    seen, chunks = np.zeros(len(pts), dtype=bool), 0
    for a, b, nn, d2 in sorted_neighbourhoods(tree, pts, radius):
        chunks += 1
        assert nn.shape == d2.shape and nn.shape[0] == b - a and d2.dtype == F32
        assert ((nn < 0) == ~np.isfinite(d2)).all()  # padding: index -1, distance inf
        for r in range(b - a):
            assert set(nn[r][nn[r] >= 0].tolist()) == want[a + r]
            assert (np.diff(d2[r][nn[r] >= 0]) >= 0).all()  # ascending distance
        seen[a:b] = True
    assert seen.all() and (chunks > 1) == small_chunks
    search = RadiusSearch(pts)
    got: list[set[int]] = [set() for _ in pts]
    for g in search.groups(pts, radius):
        rows = g.rows()
        for r, i in enumerate(g.idx):
            got[int(i)] = set(search.order[g.j[rows == r]].tolist())
    assert got == want


def test_ball_neighbourhoods_are_scipys_ball() -> None:
    pts = _cloud(seed=2).astype(np.float64)
    tree = cKDTree(pts)
    q = np.vstack([pts[::7], [[5.0, 5.0, 5.0]]])  # the last has no neighbour
    radius = 0.12
    want = tree.query_ball_point(q, radius * (1 + 1e-12))
    rows = 0
    for a, b, dist, valid, safe in ball_neighbourhoods(tree, q, radius):
        assert dist.shape == valid.shape == safe.shape and dist.shape[0] == b - a
        assert (safe[~valid] == 0).all()
        for r in range(b - a):
            assert sorted(safe[r][valid[r]].tolist()) == sorted(want[a + r])
            np.testing.assert_allclose(
                dist[r][valid[r]], np.linalg.norm(pts[safe[r][valid[r]]] - q[a + r], axis=1)
            )
        rows += b - a
    assert rows == len(q) and not valid[-1].any()


def test_padded_chunks_cover_in_order_and_stay_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(neighbours, "PADDED_CHUNK_ENTRIES", 100)
    counts = np.array([3, 50, 1, 1, 120, 2, 2, 2, 30, 30, 30, 30])
    chunks = padded_chunks(counts)
    assert [a for a, _ in chunks][0] == 0 and chunks[-1][1] == counts.size
    assert all(b0 == a1 for (_, b0), (a1, _) in zip(chunks[:-1], chunks[1:], strict=True))
    for a, b in chunks:
        assert b - a == 1 or counts[a:b].max() * (b - a) <= 100  # one row may exceed the bound
    assert (4, 5) in chunks  # the 120-neighbour row alone
