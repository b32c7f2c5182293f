"""The full-resolution PatchMatch (step 3 of :mod:`descloc.mvs.cpu_stereo`): a vectorised
PatchMatch on per-pixel planes n . X = d in the reference camera frame. Candidate plane fields
(neighbours' planes propagated from a few pixels away, depth and normal perturbations of
decreasing size) are scored with per-pixel source coordinates (``cv2.remap``) and the robust
NCC of :mod:`descloc.mvs.ncc`; each pixel keeps the best."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from descloc.mvs.ncc import RefStats, TopK, top_k
from descloc.mvs.views import Source

if TYPE_CHECKING:
    from descloc.mvs.options import CpuStereoOptions

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


class FieldScorer:
    """Scores per-pixel plane fields (n . X = d in the reference camera frame)."""

    def __init__(
        self,
        ref_img: F32,
        K: F64,
        sources: list[Source],
        options: CpuStereoOptions,
        z_range: tuple[float, float],
    ) -> None:
        h, w = ref_img.shape
        self.shape = (h, w)
        self.stats = RefStats(ref_img, options.window_radius, options.min_texture_std)
        Kinv = np.linalg.inv(K)
        xs = np.arange(w, dtype=np.float64)[None, :]
        ys = np.arange(h, dtype=np.float64)[:, None]
        self.rx = (Kinv[0, 0] * xs + Kinv[0, 2]).astype(np.float32)
        self.ry = (Kinv[1, 1] * ys + Kinv[1, 2]).astype(np.float32)
        self.ray_norm = np.sqrt(self.rx**2 + self.ry**2 + 1.0).astype(np.float32)
        self.cos_max_inc = np.float32(math.cos(math.radians(options.max_incidence_deg)))
        self.sources = sources
        self.k = top_k(options.top_k, len(sources))
        self.z_range = z_range
        # per source: M p (3 planes) with M = K_s R K^-1, and b = K_s t
        self.proj = []
        for s in sources:
            M = s.K @ s.R @ Kinv
            mp = [(M[i, 0] * xs + M[i, 1] * ys + M[i, 2]).astype(np.float32) for i in range(3)]
            self.proj.append((mp, (s.K @ s.t).astype(np.float32)))

    def depth(self, n: F32, d: F32) -> tuple[F32, NDArray[np.bool_]]:
        a = n[..., 0] * self.rx + n[..., 1] * self.ry + n[..., 2]
        ok = a >= self.cos_max_inc * self.ray_norm
        with np.errstate(divide="ignore", invalid="ignore"):
            z = d / a
        ok &= (z >= self.z_range[0]) & (z <= self.z_range[1])
        return z.astype(np.float32), ok

    def score(self, n: F32, d: F32) -> F32:
        z, ok = self.depth(n, d)
        z = np.where(ok, z, np.float32(1.0))
        top = TopK(self.shape, self.k)
        for s, (mp, b) in zip(self.sources, self.proj, strict=True):
            hs, ws = s.image.shape
            wz = z * mp[2] + b[2]
            u = (z * mp[0] + b[0]) / wz
            v = (z * mp[1] + b[1]) / wz
            inside = (wz > 0) & (u >= 0) & (u <= ws - 1) & (v >= 0) & (v <= hs - 1)
            warped = cv2.remap(s.image, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            ncc = self.stats.ncc(warped)
            ncc[~inside] = -1.0
            top.add(ncc)
        score = top.mean()
        score[~ok] = -np.inf
        return score


def _rotation(axis: int, angle: float) -> F32:
    c, s = math.cos(angle), math.sin(angle)
    if axis == 0:
        R = [[1, 0, 0], [0, c, -s], [0, s, c]]
    else:
        R = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return np.asarray(R, np.float32)


def _shift(a: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """out[y, x] = a[y + dy, x + dx], edges replicated."""
    h, w = a.shape[:2]
    yi = np.clip(np.arange(h) + dy, 0, h - 1)
    xi = np.clip(np.arange(w) + dx, 0, w - 1)
    return a[yi][:, xi]


def patch_match(
    scorer: FieldScorer, n: F32, d: F32, iterations: int, rel_depth_step: float
) -> tuple[F32, F32, F32]:
    """Coordinate descent over candidate plane fields, each pixel keeping the best; per
    round: the planes of the pixels ``step`` away in the four directions (4, 2, 1, ...
    pixels), the depth scaled by 1 +- delta, the normal tilted by +-angle about the camera's
    x and y axes (through the same 3D point); delta and angle halve every round. Updates
    n and d in place; returns (score, n, d)."""
    score = scorer.score(n, d)
    for it in range(iterations):
        step = max(1, 4 >> it)
        angle = math.radians(8.0) / 2**it
        delta = rel_depth_step / 2**it
        moves: list[tuple[str, float, float]] = [
            ("shift", step, 0),
            ("shift", -step, 0),
            ("shift", 0, step),
            ("shift", 0, -step),
            ("scale", 1 + delta, 0),
            ("scale", 1 / (1 + delta), 0),
            ("tilt", 0, angle),
            ("tilt", 0, -angle),
            ("tilt", 1, angle),
            ("tilt", 1, -angle),
        ]
        for kind, p, q in moves:
            if kind == "shift":
                cn, cd = _shift(n, int(p), int(q)), _shift(d, int(p), int(q))
            elif kind == "scale":
                cn, cd = n, d * np.float32(p)
            else:
                cn, cd = _tilt(scorer, n, d, int(p), q)
            cs = scorer.score(cn, cd)
            better = cs > score
            np.copyto(score, cs, where=better)
            np.copyto(n, cn, where=better[..., None])
            np.copyto(d, cd, where=better)
    return score, n, d


def _tilt(scorer: FieldScorer, n: F32, d: F32, axis: int, angle: float) -> tuple[F32, F32]:
    """Normals rotated about a camera axis, planes through the same pixel points."""
    z, _ = scorer.depth(n, d)
    n2 = n @ _rotation(axis, angle).T
    a2 = n2[..., 0] * scorer.rx + n2[..., 1] * scorer.ry + n2[..., 2]
    return n2.astype(np.float32), (z * a2).astype(np.float32)
