"""Port of PCL's 3D Harris keypoints, ``pcl::HarrisKeypoint3D`` with method HARRIS (PCL 1.15).

The algorithm as implemented, its parameters and deviations: docs/pcl_algorithms.md.

Followed: ``keypoints/include/pcl/keypoints/harris_3d.h`` (constructor defaults: radius
0.01, threshold 0.0, ``refine_ = true``, ``nonmax_ = true``) and
``keypoints/include/pcl/keypoints/impl/harris_3d.hpp`` (PCL >= 1.13, after PR #5365), whose
line numbers below are approximate:

* ``calculateNormalCovar`` (~l. 94-181), SSE branch (x86 builds): over the radius neighbours
  (the query point included), skip a neighbour when ``normal_x`` is not finite (only ``normal_x``
  is tested, so a NaN ``normal_y`` still poisons the sums), sum ``xx xy xz yy yz zz`` of the
  normals, then *divide* each sum by ``float(count)`` (count of normals used); all zero when
  none counts. Normals are used as given (not renormalised).
* ``initCompute`` (~l. 183-227): without normals, ``NormalEstimation`` over the same radius
  (``setRadiusSearch(search_radius_)``); organised clouds (integral-image normals) are not ported.
* ``responseHarris`` (~l. 309-348): response 0 for non-finite points; ``trace = c0 + c5 + c7``;
  if ``trace != 0``: ``det = c0*c5*c7 + 2*c1*c2*c6 - c2*c2*c5 - c1*c1*c7 - c6*c6*c0`` and
  ``response = 0.04f + det - 0.04f * trace * trace``, evaluated left to right in float32.
  (With unit normals ``trace`` is 1, so this is ``det`` up to rounding.)
* ``detectKeypoints`` (~l. 229-307): without non-maximum suppression every point is returned
  with its response (no threshold, no refinement). With it, a point is a candidate when its
  position and response are finite and ``response >= threshold`` (PCL skips ``< threshold``); it
  is kept unless some radius neighbour has a *strictly* greater response (ties all survive, a
  NaN neighbour never suppresses). Then ``refineCorners`` when ``refine``.
* ``refineCorners`` (last function, ~l. 495-535): up to 10 times, over the radius neighbours of
  the current position with finite ``normal_x``, ``NNT = sum n n^T`` and ``NNTp = sum n n^T p``
  (float32); if ``LDLT(NNT).rcond() > 1e-4`` move to ``NNT^-1 NNTp``; stop when the squared move
  is ``<= 1e-6``. The response is not recomputed.

Radius searches are FLANN's: squared float32 distance ``dx*dx + dy*dy + dz*dz`` strictly below
``float(r*r)``; the tree holds only finite points (``neighbours.RadiusSearch``).

Deviations (none changes which formula is evaluated):

* PCL sums the float32 products sequentially in float32 in FLANN's distance order; here the
  float32 products are summed in float64 (in no particular order) and rounded to float32 before
  the division, so covariances and responses agree with PCL's to ~1e-7. Where responses are
  equal up to rounding (e.g. flat regions with the default threshold 0) the surviving set can
  therefore differ, as it also does between PCL builds.
* Keypoints come out in point-index order (PCL's OpenMP loop pushes them in thread order).
* Eigen's ``LDLT::rcond`` is an L1 estimate (Hager/Higham); the exact L1 reciprocal condition
  number is used instead, and the 3x3 system is solved in float64 (sums rounded to float32
  first, as PCL's ``Matrix3f``).
* Normals, when not given, are estimated by PCA with float64 moments (smallest eigenvector of
  the neighbourhood covariance, NaN with fewer than 3 neighbours, flipped towards the viewpoint
  at the origin as ``flipNormalTowardsViewpoint``) instead of PCL's float32 ``eigen33``. PCL uses
  the one ``search_radius_`` for normals, response, suppression and refinement; here
  ``search_radius`` may set the normal radius separately (default: ``radius``). ``radius`` has no
  default (PCL's is 0.01).
* Input points and a search surface are the same cloud (no ``setSearchSurface``/indices).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from descloc.features3d.neighbours import (
    Group,
    RadiusSearch,
    SelfNeighbourhoods,
    squared_norms_f32,
)

F32 = np.float32
HARRIS_K = F32(0.04)
REFINE_MAX_ITERATIONS = 10
REFINE_MIN_RCOND = 1e-4
REFINE_CONVERGED_SQ = 1e-6
NORMAL_MIN_POINTS = 3


@dataclass(kw_only=True)
class Harris3DOptions:
    """Parameters of pcl::HarrisKeypoint3D (method HARRIS); defaults are PCL's."""

    radius: float
    threshold: float = 0.0
    non_max_suppression: bool = True
    refine: bool = True
    search_radius: float | None = None


def _is_positive(x: object) -> bool:
    return isinstance(x, numbers.Real) and math.isfinite(x) and x > 0


def _validate(options: Harris3DOptions) -> None:
    r, s, t = options.radius, options.search_radius, options.threshold
    if not _is_positive(r):
        raise ValueError(f"radius must be a positive finite number, got {r!r}")
    if s is not None and not _is_positive(s):
        raise ValueError(f"search_radius must be None or a positive finite number, got {s!r}")
    if not isinstance(t, numbers.Real) or not math.isfinite(t):
        raise ValueError(f"threshold must be a finite number, got {t!r}")


def _normals(search: RadiusSearch, hoods: Iterable[Group]) -> np.ndarray:
    """PCA normals of the search's own points (moments about the query point, float64 sums)."""
    pts = search.pts
    cols = [np.ascontiguousarray(pts[:, k]) for k in range(3)]
    out = np.full(pts.shape, np.nan, dtype=F32)
    for g in hoods:
        rows = g.rows()
        d = [c[g.j] - c[g.idx][rows] for c in cols]
        cnt = g.counts.astype(np.float64)
        s = [g.sum(dk) for dk in d]
        c = np.maximum(cnt, 1)
        cov = np.empty((g.idx.size, 3, 3))
        for a in range(3):
            for b in range(a, 3):
                cov[:, a, b] = cov[:, b, a] = g.sum(d[a] * d[b]) - s[a] * s[b] / c
        _, vec = np.linalg.eigh(cov)
        nrm = vec[:, :, 0]
        # flipNormalTowardsViewpoint with the viewpoint at the origin
        flip = np.einsum("ni,ni->n", -pts[g.idx].astype(np.float64), nrm) < 0
        nrm[flip] = -nrm[flip]
        nrm[cnt < NORMAL_MIN_POINTS] = np.nan
        out[g.idx] = nrm
    return out


def _harris_response(nrm: np.ndarray, hoods: Iterable[Group], n: int) -> np.ndarray:
    """responseHarris (calculateNormalCovar + HARRIS) for n queries, as float32."""
    nx, ny, nz = (np.ascontiguousarray(nrm[:, k], dtype=F32) for k in range(3))
    out = np.zeros(n, dtype=F32)
    for g in hoods:
        x = nx[g.j]
        ok = np.isfinite(x)  # PCL tests normal_x only
        x = np.where(ok, x, F32(0))
        y = np.where(ok, ny[g.j], F32(0))
        z = np.where(ok, nz[g.j], F32(0))
        cnt = g.sum(ok).astype(F32)
        den = np.where(cnt > 0, cnt, F32(1))
        c = [g.sum(u * w).astype(F32) / den for u, w in ((x, x), (x, y), (x, z), (y, y), (y, z))]
        out[g.idx] = _harris_formula(*c, g.sum(z * z).astype(F32) / den)
    return out


def _harris_formula(c0, c1, c2, c5, c6, c7) -> np.ndarray:
    """PCL's HARRIS response from the covariance coefficients (float32, PCL's operation order)."""
    with np.errstate(invalid="ignore", over="ignore"):
        trace = (c0 + c5) + c7
        det = c0 * c5 * c7 + F32(2) * c1 * c2 * c6 - c2 * c2 * c5 - c1 * c1 * c7 - c6 * c6 * c0
        resp = (HARRIS_K + det) - HARRIS_K * trace * trace
    return np.where(trace != 0, resp, F32(0)).astype(F32)


def _non_max_suppression(
    search: RadiusSearch, hoods: SelfNeighbourhoods, resp: np.ndarray, threshold: float
) -> np.ndarray:
    """Indices (into the search's points) that survive PCL's non-maximum suppression."""
    cand = np.isfinite(resp) & ~(resp < F32(threshold))  # PCL skips intensity < threshold
    suppressed = np.zeros(resp.size, dtype=bool)
    if hoods.cache is not None:
        for g in hoods:
            # PCL: (*response)[idx] < (*response)[index] for any radius neighbour
            suppressed[g.idx] = g.any(resp[g.j] > resp[g.idx][g.rows()])
    else:
        ci = np.flatnonzero(cand)
        for g in search.groups(search.pts[ci], hoods.radius, ordered=True):
            suppressed[ci[g.idx]] = g.any(resp[g.j] > resp[ci[g.idx]][g.rows()])
    return np.flatnonzero(cand & ~suppressed)


def _refine_corners(
    search: RadiusSearch, nrm: np.ndarray, corners: np.ndarray, radius: float
) -> np.ndarray:
    """PCL refineCorners: iterate corner = (sum n n^T)^-1 (sum n n^T p) over radius neighbours."""
    cur = np.array(corners, dtype=F32, copy=True).reshape(-1, 3)
    active = np.arange(cur.shape[0])
    pts = search.pts
    for _ in range(REFINE_MAX_ITERATIONS):
        if active.size == 0:
            break
        q = cur[active]
        nnt = np.zeros((active.size, 3, 3))
        nntp = np.zeros((active.size, 3))
        for g in search.groups(q, radius):
            ok = np.isfinite(nrm[g.j, 0])
            n = np.where(ok[:, None], nrm[g.j], F32(0)).astype(np.float64)
            npd = np.einsum("ki,ki->k", n, pts[g.j].astype(np.float64))  # n . p
            for a in range(3):
                nntp[g.idx, a] = g.sum(n[:, a] * npd)
                for b in range(a, 3):
                    nnt[g.idx, a, b] = nnt[g.idx, b, a] = g.sum(n[:, a] * n[:, b])
        nnt = nnt.astype(F32).astype(np.float64)  # PCL accumulates Matrix3f / Vector3f
        nntp = nntp.astype(F32).astype(np.float64)
        with np.errstate(all="ignore"):
            rcond = 1.0 / np.linalg.cond(nnt, 1)
        good = np.isfinite(rcond) & (rcond > REFINE_MIN_RCOND)
        new = q.copy()
        if good.any():
            new[good] = np.linalg.solve(nnt[good], nntp[good][..., None])[..., 0].astype(F32)
        delta = new - q
        sq = squared_norms_f32(delta)
        cur[active] = new
        active = active[~(sq <= F32(REFINE_CONVERGED_SQ))]
    return cur


def harris3d_keypoints(
    points: np.ndarray, normals: np.ndarray | None, options: Harris3DOptions
) -> tuple[np.ndarray, np.ndarray]:
    """(K,3) float32 keypoint positions and (K,) float32 responses (pcl::HarrisKeypoint3D).

    ``normals`` (N,3) may hold NaNs (skipped as in PCL); ``None`` estimates them over
    ``options.search_radius`` (default ``options.radius``). Keypoints come in point-index order.
    Without non-maximum suppression all N points are returned with their responses.
    """
    _validate(options)
    pts = np.asarray(points, dtype=F32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be an (N,3) array, got shape {pts.shape}")
    if normals is not None:
        nrm_all = np.asarray(normals, dtype=F32)
        if nrm_all.shape != pts.shape:
            raise ValueError(
                f"normals must have the points' shape {pts.shape}, got {nrm_all.shape}"
            )
    radius = float(options.radius)
    fidx = np.flatnonzero(np.isfinite(pts).all(axis=1))
    resp_all = np.zeros(pts.shape[0], dtype=F32)
    if fidx.size == 0:
        if not options.non_max_suppression:
            return pts.copy(), resp_all
        return np.zeros((0, 3), dtype=F32), np.zeros(0, dtype=F32)
    search = RadiusSearch(pts[fidx])
    orig = fidx[search.order]  # internal index -> caller's index
    hoods = SelfNeighbourhoods(search, radius)
    if normals is None:
        sr = radius if options.search_radius is None else float(options.search_radius)
        same = F32(sr) == F32(radius)
        nrm = _normals(search, hoods if same else SelfNeighbourhoods(search, sr))
    else:
        nrm = np.ascontiguousarray(nrm_all[orig])
    resp = _harris_response(nrm, hoods, search.pts.shape[0])
    if not options.non_max_suppression:
        resp_all[orig] = resp
        return pts.copy(), resp_all
    keep = _non_max_suppression(search, hoods, resp, options.threshold)
    keep = keep[np.argsort(orig[keep])]
    kp = search.pts[keep]
    if options.refine and keep.size:
        kp = _refine_corners(search, nrm, kp, radius)
    return np.ascontiguousarray(kp, dtype=F32), resp[keep]


__all__ = ["Harris3DOptions", "harris3d_keypoints"]
