"""Tests for the port of PCL's HarrisKeypoint3D (HARRIS response), against plain-loop
transcriptions of PCL's code and on synthetic shapes with known corners.

PCL ships no unit test for HarrisKeypoint3D (test/keypoints has SIFT and ISS only), so there are
no reference values to port.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from descloc.features3d import harris3d, neighbours
from descloc.features3d.harris3d import Harris3DOptions, harris3d_keypoints
from descloc.features3d.neighbours import RadiusSearch, SelfNeighbourhoods

F32 = np.float32
CORNERS = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])


def _cube(n_per_face: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random samples of the unit cube's surface and their exact (outward) face normals."""
    pts, nrm = [], []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        for side in (0.0, 1.0):
            p = np.empty((n_per_face, 3))
            p[:, axis] = side
            p[:, others] = rng.random((n_per_face, 2))
            n = np.zeros((n_per_face, 3))
            n[:, axis] = 1.0 if side else -1.0
            pts.append(p)
            nrm.append(n)
    return np.concatenate(pts).astype(F32), np.concatenate(nrm).astype(F32)


def _pcl_neighbours(pts: np.ndarray, q: np.ndarray, radius: float) -> list[int]:
    """FLANN radius search: float32 squared distance strictly below float(r*r), by distance."""
    r2 = F32(float(F32(radius)) ** 2)
    diff = pts - q.astype(F32)
    d2 = diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1] + diff[:, 2] * diff[:, 2]
    inside = np.flatnonzero(d2 < r2)
    return [int(k) for k in inside[np.argsort(d2[inside], kind="stable")]]


def _pcl_response_loop(pts: np.ndarray, nrm: np.ndarray, i: int, radius: float) -> F32:
    """Plain transcription of calculateNormalCovar + responseHarris for point i."""
    if not np.isfinite(pts[i]).all():
        return F32(0)
    xx = xy = xz = yy = yz = zz = F32(0)
    count = 0
    for k in _pcl_neighbours(pts, pts[i], radius):
        nx, ny, nz = (F32(v) for v in nrm[k])
        if np.isfinite(nx):
            xx += nx * nx
            xy += nx * ny
            xz += nx * nz
            yy += ny * ny
            yz += ny * nz
            zz += nz * nz
            count += 1
    if count > 0:
        c = F32(count)
        covar = [xx / c, xy / c, xz / c, F32(0), xy / c, yy / c, yz / c, zz / c]
    else:
        covar = [F32(0)] * 8
    trace = covar[0] + covar[5] + covar[7]
    if trace != 0:
        det = (
            covar[0] * covar[5] * covar[7]
            + F32(2.0) * covar[1] * covar[2] * covar[6]
            - covar[2] * covar[2] * covar[5]
            - covar[1] * covar[1] * covar[7]
            - covar[6] * covar[6] * covar[0]
        )
        return F32(0.04) + det - F32(0.04) * trace * trace
    return F32(0)


def _pcl_refine_loop(pts: np.ndarray, nrm: np.ndarray, corner: np.ndarray, radius: float):
    """Plain transcription of refineCorners for one corner (float64 3x3 solve)."""
    c = corner.astype(F32).copy()
    for _ in range(10):
        nnt = np.zeros((3, 3), dtype=F32)
        nntp = np.zeros(3, dtype=F32)
        for k in _pcl_neighbours(pts, c, radius):
            if not np.isfinite(nrm[k, 0]):
                continue
            outer = np.outer(nrm[k], nrm[k]).astype(F32)
            nnt += outer
            nntp += outer @ pts[k]
        new = c
        a = nnt.astype(np.float64)
        with np.errstate(all="ignore"):
            rcond = 1.0 / np.linalg.cond(a, 1)
        if rcond > 1e-4:
            new = np.linalg.solve(a, nntp.astype(np.float64)).astype(F32)
        diff = float(np.sum((new - c) ** 2))
        c = new
        if diff <= 1e-6:
            break
    return c


def _estimate_normals(points: np.ndarray, radius: float) -> np.ndarray:
    """The normals harris3d_keypoints estimates without given ones: (N,3) float32, NaN where a
    point is not finite or has fewer than 3 radius neighbours."""
    pts = np.asarray(points, dtype=F32).reshape(-1, 3)
    out = np.full(pts.shape, np.nan, dtype=F32)
    fidx = np.flatnonzero(np.isfinite(pts).all(axis=1))
    if fidx.size:
        search = RadiusSearch(pts[fidx])
        out[fidx[search.order]] = harris3d._normals(search, SelfNeighbourhoods(search, radius))
    return out


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


# ---------------------------------------------------------------------------- response


def test_response_equals_plain_loop_transcription() -> None:
    rng = np.random.default_rng(7)
    pts = rng.random((400, 3)).astype(F32)
    # unnormalised normals so that trace != 1 and the 0.04 * trace^2 term matters
    nrm = rng.normal(size=(400, 3))
    nrm *= rng.uniform(0.5, 1.5, (400, 1)) / np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = nrm.astype(F32)
    nrm[rng.choice(400, 60, replace=False), 0] = np.nan  # skipped neighbours
    pts[0] = (5.0, 5.0, 5.0)  # isolated, with a NaN normal: no normal counts -> trace 0 -> 0
    nrm[0, 0] = np.nan
    nrm[1, 1] = np.nan  # finite normal_x, NaN normal_y: PCL includes it -> NaN covariance
    radius = 0.2
    opts = Harris3DOptions(radius=radius, non_max_suppression=False)
    pos, resp = harris3d_keypoints(pts, nrm, opts)
    assert pos.shape == (400, 3) and resp.shape == (400,) and resp.dtype == F32
    np.testing.assert_array_equal(pos, pts)
    assert resp[0] == 0.0
    near_1 = [i for i in range(400) if 1 in _pcl_neighbours(pts, pts[i], radius)]
    assert np.isnan(resp[near_1]).all()
    check = [0, 1, *rng.choice(np.arange(2, 400), 30, replace=False)]
    want = np.array([_pcl_response_loop(pts, nrm, i, radius) for i in check])
    np.testing.assert_allclose(resp[check], want, rtol=0, atol=1e-6, equal_nan=True)
    finite = np.isfinite(want)
    assert np.abs(want[finite]).max() > 1e-3  # non-trivial responses were compared


def test_response_of_exact_cube_faces_edges_and_corner() -> None:
    # exact normals: flat face -> 0.04 + 0 - 0.04 * 1 * 1 == 0 exactly; the corner mixes three
    # orthogonal normals, det = w1 w2 w3 (their fractions)
    rng = np.random.default_rng(0)
    pts, nrm = _cube(1500, rng)
    _, resp = harris3d_keypoints(pts, nrm, Harris3DOptions(radius=0.1, non_max_suppression=False))
    dist_edge = np.sort(np.minimum(pts, 1 - pts), axis=1)[:, 1]  # distance to nearest edge
    assert (resp[dist_edge > 0.1] == 0).all()
    near_corner = np.linalg.norm(pts[:, None] - CORNERS[None].astype(F32), axis=2).min(1) < 0.02
    assert resp[near_corner].min() > 0.02 and resp.max() <= 1 / 27 + 1e-6


# ---------------------------------------------------------------------------- keypoints


@pytest.mark.parametrize("refine", [False, True])
def test_cube_keypoints_at_corners_estimated_normals(refine: bool) -> None:
    rng = np.random.default_rng(1)
    pts, _ = _cube(1500, rng)
    radius = 0.1
    kp, resp = harris3d_keypoints(
        pts, None, Harris3DOptions(radius=radius, threshold=5e-3, refine=refine)
    )
    d = np.linalg.norm(kp[:, None].astype(np.float64) - CORNERS[None], axis=2)
    assert kp.shape[0] >= 8 and (resp >= 5e-3).all()
    # PCA normals blur the corner over ~2 radii: the unrefined peak lies within ~1 radius of the
    # corner, refinement pulls it to about a quarter radius; nothing on faces or edges
    bound = 0.4 * radius if refine else 1.5 * radius
    assert d.min(axis=1).max() < bound  # every keypoint is near a corner
    assert d.min(axis=0).max() < bound  # every corner has a keypoint


def test_cube_refine_converges_to_exact_corners() -> None:
    rng = np.random.default_rng(2)
    pts, nrm = _cube(1500, rng)
    opts = Harris3DOptions(radius=0.1, threshold=1e-3, refine=False)
    raw, resp_raw = harris3d_keypoints(pts, nrm, opts)
    ref, resp_ref = harris3d_keypoints(pts, nrm, dataclasses.replace(opts, refine=True))
    assert raw.shape == ref.shape == (8, 3)
    np.testing.assert_array_equal(resp_raw, resp_ref)  # refinement keeps the response
    d_raw = np.linalg.norm(raw[:, None].astype(np.float64) - CORNERS[None], axis=2).min(1)
    d_ref = np.linalg.norm(ref[:, None].astype(np.float64) - CORNERS[None], axis=2).min(1)
    assert d_raw.min() > 1e-3  # the unrefined keypoints are sample points, off the corner
    assert d_ref.max() < 1e-5  # the planes' least-squares intersection is the corner


def test_refine_equals_plain_loop_transcription() -> None:
    rng = np.random.default_rng(3)
    pts, nrm = _cube(800, rng)
    pts = (pts + rng.normal(scale=0.004, size=pts.shape)).astype(F32)
    nrm = nrm + rng.normal(scale=0.05, size=nrm.shape)
    nrm = (nrm / np.linalg.norm(nrm, axis=1, keepdims=True)).astype(F32)
    nrm[rng.choice(len(nrm), 200, replace=False), 0] = np.nan
    radius = 0.15
    raw, _ = harris3d_keypoints(
        pts, nrm, Harris3DOptions(radius=radius, threshold=1e-3, refine=False)
    )
    assert raw.shape[0] >= 8
    search = RadiusSearch(pts)
    got = harris3d._refine_corners(search, nrm[search.order], raw, radius)
    want = np.array([_pcl_refine_loop(pts, nrm, c, radius) for c in raw])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    assert np.abs(got - raw).max() > 1e-3  # the corners did move


def test_plane_has_no_keypoints_above_positive_threshold() -> None:
    rng = np.random.default_rng(4)
    uv = rng.random((3000, 2))
    rot = _rotation(rng)
    pts = (np.column_stack([uv, np.zeros(3000)]) @ rot.T + [0.3, -0.2, 1.0]).astype(F32)
    kp, _ = harris3d_keypoints(pts, None, Harris3DOptions(radius=0.08, threshold=1e-4))
    assert kp.shape == (0, 3)


def test_default_threshold_and_ties_follow_pcl() -> None:
    # z = 0 plane with exact normals: every response is exactly 0; PCL keeps responses
    # >= threshold and suppresses only on a strictly greater neighbour, so all points survive
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.random((500, 2)), np.zeros(500)]).astype(F32)
    nrm = np.tile(F32([0, 0, 1]), (500, 1))
    opts = Harris3DOptions(radius=0.1)
    assert (opts.threshold, opts.non_max_suppression, opts.refine) == (0.0, True, True)
    kp, resp = harris3d_keypoints(pts, nrm, dataclasses.replace(opts, refine=False))
    assert kp.shape == (500, 3) and (resp == 0).all()
    np.testing.assert_array_equal(kp, pts)  # in point order
    kp, _ = harris3d_keypoints(pts, nrm, dataclasses.replace(opts, threshold=1e-12))
    assert kp.shape == (0, 3)
    # refine: n n^T sums to a rank-1 matrix, rcond ~ 0, so the points stay where they are
    kp, _ = harris3d_keypoints(pts, nrm, opts)
    np.testing.assert_array_equal(kp, pts)


def test_non_max_suppression_semantics() -> None:
    pts = np.column_stack([np.arange(8.0), np.zeros(8), np.zeros(8)]).astype(F32)
    # 1 and 2 tie (both kept); 0, 3 and 6 have a strictly greater neighbour; 4 is NaN (never a
    # keypoint, never suppresses 5); 7 ties with its only neighbour 6
    resp = np.array([1, 3, 3, 2, np.nan, 5, 0.5, 0.5], dtype=F32)
    search = RadiusSearch(pts)
    for warm in (False, True):  # streaming path, then the cached-neighbourhood path
        hoods = SelfNeighbourhoods(search, 1.5)
        if warm:
            list(hoods)
            assert hoods.cache is not None
        for thr, want in ((0.0, [1, 2, 5, 7]), (0.5, [1, 2, 5, 7]), (0.6, [1, 2, 5]), (9, [])):
            keep = harris3d._non_max_suppression(search, hoods, resp[search.order], thr)
            assert sorted(search.order[keep].tolist()) == want, (warm, thr)


def test_rigid_motion_moves_keypoints() -> None:
    rng = np.random.default_rng(6)
    pts, _ = _cube(1500, rng)
    rot, t = _rotation(rng), np.array([1.5, -2.0, 0.7])
    moved = (pts.astype(np.float64) @ rot.T + t).astype(F32)
    for refine in (False, True):
        opts = Harris3DOptions(radius=0.1, threshold=1e-3, refine=refine)
        kp, resp = harris3d_keypoints(pts, None, opts)
        kp2, resp2 = harris3d_keypoints(moved, None, opts)
        assert kp.shape == kp2.shape and kp.shape[0] >= 8
        expect = kp.astype(np.float64) @ rot.T + t
        np.testing.assert_allclose(kp2, expect, atol=2e-4, rtol=0)  # same (point) order
        np.testing.assert_allclose(resp2, resp, atol=1e-5, rtol=0)


def test_chunking_and_cache_do_not_change_results(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(8)
    pts, _ = _cube(600, rng)
    opts = Harris3DOptions(radius=0.12, threshold=1e-3)
    ref = harris3d_keypoints(pts, None, opts)
    ref_all = harris3d_keypoints(pts, None, dataclasses.replace(opts, non_max_suppression=False))
    monkeypatch.setattr(neighbours, "PAIR_CHUNK_ENTRIES", 3000)
    monkeypatch.setattr(neighbours, "SDM_BLOCK_ENTRIES", 500)
    monkeypatch.setattr(neighbours, "SDM_MAX_ROWS", 16)
    monkeypatch.setattr(neighbours, "PAIR_CACHE_BYTES", 0)
    got = harris3d_keypoints(pts, None, opts)
    got_all = harris3d_keypoints(pts, None, dataclasses.replace(opts, non_max_suppression=False))
    np.testing.assert_allclose(got[0], ref[0], atol=1e-6, rtol=0)
    np.testing.assert_allclose(got[1], ref[1], atol=1e-7, rtol=0)
    np.testing.assert_allclose(got_all[1], ref_all[1], atol=1e-7, rtol=0)


def test_non_finite_points_are_skipped() -> None:
    rng = np.random.default_rng(9)
    pts, nrm = _cube(400, rng)
    holes = np.insert(pts, [5, 100, 1000], np.nan, axis=0)
    hnrm = np.insert(nrm, [5, 100, 1000], 0.0, axis=0)
    opts = Harris3DOptions(radius=0.15, non_max_suppression=False)
    _, resp = harris3d_keypoints(pts, nrm, opts)
    pos, hresp = harris3d_keypoints(holes, hnrm, opts)
    bad = ~np.isfinite(holes).all(axis=1)
    assert bad.sum() == 3 and (hresp[bad] == 0).all() and np.isnan(pos[bad]).all()
    np.testing.assert_array_equal(hresp[~bad], resp)
    kp, _ = harris3d_keypoints(holes, hnrm, dataclasses.replace(opts, non_max_suppression=True))
    assert np.isfinite(kp).all()


def test_estimated_normals_on_sphere() -> None:
    rng = np.random.default_rng(10)
    v = rng.normal(size=(3000, 3))
    far = [[5.0, 5.0, 5.0], [5.0, 5.0, 5.05]]  # two points: each has 2 < 3 neighbours
    pts = np.vstack([v / np.linalg.norm(v, axis=1, keepdims=True), far]).astype(F32)
    n = _estimate_normals(pts, 0.2)
    assert np.isnan(n[-2:]).all()
    cos = np.einsum("ij,ij->i", n[:-2].astype(np.float64), pts[:-2])
    assert cos.max() < -0.99  # radial, flipped towards the viewpoint at the origin


# ---------------------------------------------------------------------------- options


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"radius": 0.0}, "radius"),
        ({"radius": -1.0}, "radius"),
        ({"radius": float("nan")}, "radius"),
        ({"radius": float("inf")}, "radius"),
        ({"radius": 0.1, "search_radius": 0.0}, "search_radius"),
        ({"radius": 0.1, "search_radius": -0.5}, "search_radius"),
        ({"radius": 0.1, "threshold": float("nan")}, "threshold"),
    ],
)
def test_bad_options_raise(kwargs: dict, name: str) -> None:
    pts = np.zeros((4, 3), dtype=F32)
    with pytest.raises(ValueError, match=f"^{name} "):
        harris3d_keypoints(pts, None, Harris3DOptions(**kwargs))


def test_bad_inputs_raise_and_options_are_keyword_only() -> None:
    with pytest.raises(ValueError, match="points"):
        harris3d_keypoints(np.zeros((4, 2)), None, Harris3DOptions(radius=0.1))
    with pytest.raises(ValueError, match="normals"):
        harris3d_keypoints(np.zeros((4, 3)), np.zeros((3, 3)), Harris3DOptions(radius=0.1))
    with pytest.raises(TypeError):
        Harris3DOptions(0.1)  # type: ignore[misc]
    kp, resp = harris3d_keypoints(np.zeros((0, 3)), None, Harris3DOptions(radius=0.1))
    assert kp.shape == (0, 3) and resp.shape == (0,)
