"""A CPU multi-view stereo backend that writes COLMAP's dense maps, and COLMAP's fusion.

COLMAP's dense pipeline is undistort -> PatchMatch stereo -> stereo fusion. pycolmap's
PatchMatch needs CUDA; :func:`run_cpu_stereo` replaces it on the CPU and writes the same files
(``stereo/depth_maps/NAME.{photometric,geometric}.bin`` and ``stereo/normal_maps/...``) into an
undistorted workspace, so :func:`fuse` (``pycolmap.stereo_fusion``) can run on them unchanged.

Algorithm, per reference image (vectorised numpy/OpenCV, images processed in parallel):

1. Source views: the images sharing the most sparse points with the reference whose 75th
   percentile triangulation angle over those points is at least ``min_triangulation_angle_deg``
   (COLMAP's own ``__auto__`` rule). Depth range: percentiles of the depths of the sparse points
   the image observes, widened by ``depth_margin``.
2. Plane sweep at ``coarse_scale`` over several plane *directions* (Gallup et al. 2007): the
   fronto-parallel one plus the scene's dominant planes (ground, facades) found from the sparse
   points' local normals, so slanted planes seen at grazing angles get exact window warps. Each
   plane induces one homography per source (``cv2.warpPerspective``); photo-consistency is the
   windowed NCC (``cv2.boxFilter`` sums) per source, aggregated as the mean of the best
   ``top_k`` sources (robust to occlusion); planes are sampled uniformly in inverse distance,
   the winner refined by a parabola through its neighbours' scores.
3. Refinement at full resolution, a vectorised PatchMatch on per-pixel planes: candidate plane
   fields (neighbours' planes propagated from a few pixels away, depth and normal
   perturbations of decreasing size) are scored with per-pixel source coordinates
   (``cv2.remap``) and the same robust NCC; each pixel keeps the best.
4. Photometric filter (``ncc_threshold``, reference texture), then the maps are written in
   COLMAP's convention (below); then a geometric filter: a depth survives if its
   forward-backward reprojection through at least ``geom_consistency_views`` source depth
   maps closes within ``geom_max_reproj_px`` and ``geom_max_rel_depth_diff``.

Pixel convention. COLMAP's MVS (PatchMatch and fusion) back-projects pixel (row, col) of a map
along the ray through image coordinate (col, row), not through the pixel centre
(col + 0.5, row + 0.5) of COLMAP's SfM convention. Internally this module works with true pixel
centres; the written depth at (row, col) is the depth of that pixel's estimated plane along
the ray fusion will use, so fused points lie on the estimated surfaces without a half-pixel
bias. Normals are unit vectors in the camera frame pointing towards the camera, as COLMAP
writes them.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pycolmap
import scipy.sparse
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from tqdm import tqdm

from descloc.mvs.colmap_io import read_array, write_array

logger = logging.getLogger(__name__)

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


@dataclass(kw_only=True)
class CpuStereoOptions:
    """Options of :func:`run_cpu_stereo`."""

    num_source_images: int = 6  # source views per reference image, from sparse co-visibility
    num_depths: int = 128  # most plane hypotheses per sweep direction (inverse-depth sampling)
    window_radius: int = 5  # NCC window radius at full resolution (refinement)
    coarse_window_radius: int = 4  # NCC window radius of the coarse plane sweep
    coarse_scale: float = 0.5  # image scale of the plane sweep (1 = full resolution)
    sweep_step_px: float = 0.75  # largest image motion between two hypotheses (coarse pixels)
    sweep_exact_ncc: bool = True  # exact NCC in the sweep (False: pre-normalised images, faster)
    top_k: int = 3  # photo-consistency = mean NCC of the best top_k source views
    min_triangulation_angle_deg: float = 1.0  # source views need this 75th-pct. angle
    max_incidence_deg: float = 86.0  # planes seen more obliquely than this are not tried
    ncc_threshold: float = 0.45  # photometric acceptance of the aggregated NCC
    min_texture_std: float = 0.008  # reference windows with less grey std (0..1) are rejected
    normal_window_radius: int = 5  # output normals from plane fits to the depth map (0: off)
    refine_iterations: int = 2  # full-resolution PatchMatch-style refinement rounds
    max_plane_directions: int = 3  # dominant scene plane directions swept besides fronto-parallel
    geom_consistency_views: int = 2  # a depth survives if consistent with this many neighbours
    geom_max_reproj_px: float = 1.0  # forward-backward reprojection error bound (pixels)
    geom_max_rel_depth_diff: float = 0.01  # relative depth difference bound
    depth_percentiles: tuple[float, float] = (1.0, 99.0)  # sparse-point depth range ...
    depth_margin: float = 0.25  # ... widened by this fraction on either side (as COLMAP)
    write_photometric: bool = True  # keep the *.photometric.bin maps (the filter's input)
    num_threads: int = 2  # reference images processed in parallel (threads)
    cache_mb: float = 1024.0  # decoded-image cache size


# --------------------------------------------------------------------------------------------
# Workspace model


@dataclass(frozen=True)
class _View:
    """One registered image of the workspace model (undistorted pinhole camera)."""

    index: int  # position in the model's registered images (= fusion's image index)
    image_id: int
    name: str
    width: int
    height: int
    K: F64  # COLMAP pixel convention
    R: F64  # cam_from_world
    t: F64

    @property
    def center(self) -> F64:
        return -self.R.T @ self.t


def workspace_views(reconstruction: pycolmap.Reconstruction) -> list[_View]:
    """The registered images in the model's order (the order COLMAP's MVS indexes them)."""
    views = []
    for index, image_id in enumerate(reconstruction.reg_image_ids()):
        image = reconstruction.image(image_id)
        cam = reconstruction.camera(image.camera_id)
        if cam.model.name not in ("PINHOLE", "SIMPLE_PINHOLE"):
            raise ValueError(
                f"{image.name}: camera model {cam.model.name}; MVS needs an undistorted "
                "workspace (pycolmap.undistort_images)"
            )
        pose = image.cam_from_world()
        views.append(
            _View(
                index=index,
                image_id=int(image_id),
                name=image.name,
                width=int(cam.width),
                height=int(cam.height),
                K=np.asarray(cam.calibration_matrix(), np.float64),
                R=np.asarray(pose.rotation.matrix(), np.float64),
                t=np.asarray(pose.translation, np.float64),
            )
        )
    return views


@dataclass
class _SparseInfo:
    """What the sparse model tells about each view: sources, depth range, plane directions."""

    sources: list[list[int]]  # per view: source view indices
    depth_range: list[tuple[float, float] | None]  # per view: (z_min, z_max) or None
    # per view: (camera-frame unit normal pointing away from the camera, d_min, d_max) of
    # the dominant planes n . X = d worth sweeping
    planes: list[list[tuple[F64, float, float]]] = field(default_factory=list)


def _point_normals(X: F64, k: int = 12) -> tuple[F64, NDArray[np.bool_]]:
    """PCA normals of points from their k nearest neighbours, and which are planar."""
    n = len(X)
    normals = np.zeros((n, 3))
    planar = np.zeros(n, bool)
    if n < 4:
        return normals, planar
    k = min(k, n)
    _, nn = cKDTree(X).query(X, k=k, workers=-1)
    P = X[nn] - X[nn].mean(axis=1, keepdims=True)
    C = np.einsum("nki,nkj->nij", P, P)
    evals, evecs = np.linalg.eigh(C)
    normals = evecs[:, :, 0]
    total = evals.sum(axis=1)
    planar = evals[:, 0] <= 0.02 * np.maximum(total, 1e-30)
    return normals, planar


def _dominant_directions(
    normals: F64,
    max_directions: int,
    *,
    min_support: float = 0.05,
    cone_deg: float = 15.0,
    seed: int = 0,
) -> list[F64]:
    """Unit directions (sign-free) that many normals agree with, strongest first."""
    rng = np.random.default_rng(seed)
    if len(normals) > 20000:
        normals = normals[rng.choice(len(normals), 20000, replace=False)]
    remaining = normals
    total = len(normals)
    cos_cone = math.cos(math.radians(cone_deg))
    found: list[F64] = []
    while len(found) < max_directions and len(remaining) >= max(10, min_support * total):
        cand = remaining[rng.choice(len(remaining), min(500, len(remaining)), replace=False)]
        support = (np.abs(cand @ remaining.T) >= cos_cone).sum(axis=1)
        best = cand[int(np.argmax(support))]
        for _ in range(3):  # mean shift on the sign-aligned inliers
            dots = remaining @ best
            inl = np.abs(dots) >= cos_cone
            m = (remaining[inl] * np.sign(dots[inl])[:, None]).sum(axis=0)
            best = m / np.linalg.norm(m)
        inl = np.abs(remaining @ best) >= cos_cone
        if inl.sum() < min_support * total:
            break
        found.append(best)
        remaining = remaining[np.abs(remaining @ best) < math.cos(math.radians(2 * cone_deg))]
    return found


def _sparse_info(
    rec: pycolmap.Reconstruction, views: list[_View], options: CpuStereoOptions
) -> _SparseInfo:
    index_of = {v.image_id: v.index for v in views}
    xyz, obs_point, obs_view = [], [], []
    for k, point in enumerate(rec.points3D.values()):
        xyz.append(point.xyz)
        for el in point.track.elements:
            if el.image_id in index_of:
                obs_point.append(k)
                obs_view.append(index_of[el.image_id])
    X = np.asarray(xyz, np.float64).reshape(-1, 3)
    obs_point_a = np.asarray(obs_point, np.intp)
    obs_view_a = np.asarray(obs_view, np.intp)
    nv = len(views)
    A = scipy.sparse.csr_matrix(
        (np.ones(len(obs_point_a), np.float32), (obs_view_a, obs_point_a)), shape=(nv, len(X))
    )
    A.sum_duplicates()
    A.data[:] = 1.0
    shared = (A @ A.T).toarray()
    np.fill_diagonal(shared, 0)
    points_of = [A.indices[A.indptr[i] : A.indptr[i + 1]] for i in range(nv)]
    centers = np.array([v.center for v in views]).reshape(-1, 3)
    min_angle = math.radians(options.min_triangulation_angle_deg)

    normals, planar = _point_normals(X)
    directions = _dominant_directions(normals[planar], options.max_plane_directions)
    logger.info(
        "sparse model: %d points, %d views, dominant plane directions %s",
        len(X),
        nv,
        [np.round(d, 2).tolist() for d in directions],
    )

    info = _SparseInfo(sources=[], depth_range=[], planes=[])
    lo_pct, hi_pct = options.depth_percentiles
    for i, view in enumerate(views):
        order = np.argsort(-shared[i], kind="stable")
        chosen: list[int] = []
        mine = points_of[i]
        for j in order:
            if shared[i, j] <= 0 or len(chosen) >= options.num_source_images:
                break
            common = np.intersect1d(mine, points_of[j], assume_unique=True)
            if len(common) == 0:
                continue
            r1 = X[common] - centers[i]
            r2 = X[common] - centers[j]
            cosang = (r1 * r2).sum(1) / (np.linalg.norm(r1, axis=1) * np.linalg.norm(r2, axis=1))
            angle = np.arccos(np.clip(cosang, -1.0, 1.0))
            if np.percentile(angle, 75) >= min_angle:
                chosen.append(int(j))
        info.sources.append(chosen)

        Xc = X[mine] @ view.R.T + view.t
        z = Xc[:, 2]
        front = z > 0
        if front.sum() < 3:
            info.depth_range.append(None)
            info.planes.append([])
            continue
        zs = z[front]
        z_lo, z_hi = np.percentile(zs, [lo_pct, hi_pct])
        info.depth_range.append(
            (float(z_lo * (1 - options.depth_margin)), float(z_hi * (1 + options.depth_margin)))
        )
        planes = []
        pn, pp = normals[mine][front], planar[mine][front]
        for m in directions:
            n = view.R @ m
            near = pp & (np.abs(pn @ m) >= math.cos(math.radians(20.0)))
            if near.sum() < max(8, 0.03 * len(zs)):
                continue
            d = Xc[front][near] @ n
            if np.median(d) < 0:
                n, d = -n, -d
            d = d[d > 0]
            if len(d) < 8 or n[2] > math.cos(math.radians(12.0)):  # ~fronto-parallel: covered
                continue
            d_lo, d_hi = np.percentile(d, [lo_pct, hi_pct])
            planes.append(
                (
                    n,
                    float(d_lo * (1 - options.depth_margin)),
                    float(d_hi * (1 + options.depth_margin)),
                )
            )
        info.planes.append(planes)
    return info


def _read_patch_match_cfg(workspace: Path) -> dict[str, list[str] | None]:
    """``stereo/patch-match.cfg``: reference name -> explicit source names (None = auto)."""
    path = workspace / "stereo" / "patch-match.cfg"
    out: dict[str, list[str] | None] = {}
    if not path.is_file():
        return out
    lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    for ref, src in zip(lines[0::2], lines[1::2], strict=False):
        if src.startswith("__auto__") or src.startswith("__all__"):
            out[ref] = None
        else:
            out[ref] = [s.strip() for s in src.split(",") if s.strip()]
    return out


# --------------------------------------------------------------------------------------------
# Image cache


class _ImageCache:
    """Grey float32 (0..1) images of the workspace at a given scale, LRU, thread safe."""

    def __init__(self, image_dir: Path, max_bytes: float) -> None:
        self.image_dir = image_dir
        self.max_bytes = max_bytes
        self._items: OrderedDict[tuple[str, float], F32] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def get(self, name: str, scale: float) -> F32:
        key = (name, scale)
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        if scale == 1.0:
            raw = cv2.imread(str(self.image_dir / name), cv2.IMREAD_GRAYSCALE)
            if raw is None:
                raise OSError(f"Could not read image {self.image_dir / name}")
            img = raw.astype(np.float32) * np.float32(1.0 / 255.0)
        else:
            full = self.get(name, 1.0)
            h, w = full.shape
            img = cv2.resize(
                full,
                (max(1, round(w * scale)), max(1, round(h * scale))),
                interpolation=cv2.INTER_AREA,
            )
        with self._lock:
            if key not in self._items:
                self._items[key] = img
                self._bytes += img.nbytes
                while self._bytes > self.max_bytes and len(self._items) > 1:
                    _, old = self._items.popitem(last=False)
                    self._bytes -= old.nbytes
        return img


# --------------------------------------------------------------------------------------------
# Photo-consistency


class _RefStats:
    """Reference image and its windowed statistics for NCC."""

    def __init__(self, image: F32, radius: int, min_std: float) -> None:
        self.image = image
        self.ksize = (2 * radius + 1, 2 * radius + 1)
        mean = self.box(image)
        var = self.box(image * image) - mean * mean
        self.mean = mean
        self.textured = var >= np.float32(min_std**2)
        self.inv_std = (1.0 / np.sqrt(np.maximum(var, np.float32(1e-8)))).astype(np.float32)

    def box(self, a: F32) -> F32:
        return cv2.boxFilter(a, -1, self.ksize, borderType=cv2.BORDER_REFLECT)

    def normalized(self, image: F32) -> F32:
        """(image - local mean) / local std over this window size."""
        mean = self.box(image)
        var = self.box(image * image) - mean * mean
        return ((image - mean) / np.sqrt(np.maximum(var, np.float32(1e-6)))).astype(np.float32)

    def ncc(self, warped: F32) -> F32:
        """Windowed NCC of the reference with a warped source image."""
        m_s = self.box(warped)
        m_ss = self.box(warped * warped)
        m_rs = self.box(self.image * warped)
        var_s = m_ss - m_s * m_s
        np.maximum(var_s, np.float32(1e-6), out=var_s)
        cov = m_rs - self.mean * m_s
        cov *= self.inv_std
        cov /= np.sqrt(var_s)
        return cov


class _TopK:
    """Running mean of the k largest values over a sequence of arrays (sorted insertion)."""

    def __init__(self, shape: tuple[int, ...], k: int) -> None:
        self.slots = [np.full(shape, -1.0, np.float32) for _ in range(k)]

    def add(self, value: F32) -> None:
        v = value
        for i, slot in enumerate(self.slots):
            hi = np.maximum(slot, v)
            if i + 1 < len(self.slots):
                v = np.minimum(slot, v)
            self.slots[i] = hi

    def mean(self) -> F32:
        out = self.slots[0].copy()
        for s in self.slots[1:]:
            out += s
        out *= np.float32(1.0 / len(self.slots))
        return out


def _top_k(top_k: int, num_sources: int) -> int:
    """Views averaged: top_k, but at most half of the sources (rounded up)."""
    return max(1, min(top_k, (num_sources + 1) // 2))


def _index_K(K: F64, sx: float, sy: float) -> F64:
    """Intrinsics at an image scale in pixel-index coordinates (pixel (0, 0) centred at 0)."""
    Ks = np.array(K, np.float64)
    Ks[0] *= sx
    Ks[1] *= sy
    Ks[0, 2] -= 0.5
    Ks[1, 2] -= 0.5
    return Ks


@dataclass
class _Source:
    """A source view relative to the reference at one scale."""

    image: F32
    K: F64  # index convention, this scale
    R: F64  # src_from_ref rotation
    t: F64  # src_from_ref translation


def _relative(ref: _View, src: _View) -> tuple[F64, F64]:
    R = src.R @ ref.R.T
    return R, src.t - R @ ref.t


# --------------------------------------------------------------------------------------------
# Plane sweep


def _plane_sweep(
    ref_img: F32,
    K: F64,
    sources: list[_Source],
    sweeps: list[tuple[F64, float, float]],
    z_range: tuple[float, float],
    options: CpuStereoOptions,
) -> tuple[F32, F32, F32]:
    """Best plane per pixel over all sweep directions: (score, normals (H, W, 3), d)."""
    h, w = ref_img.shape
    stats = _RefStats(ref_img, options.coarse_window_radius, options.min_texture_std)
    Kinv = np.linalg.inv(K)
    xs = np.arange(w, dtype=np.float32)[None, :]
    ys = np.arange(h, dtype=np.float32)[:, None]
    rx = (Kinv[0, 0] * xs + Kinv[0, 2]).astype(np.float32)
    ry = (Kinv[1, 1] * ys + Kinv[1, 2]).astype(np.float32)
    ray_norm = np.sqrt(rx * rx + ry * ry + 1.0).astype(np.float32)
    z_min, z_max = z_range
    k = _top_k(options.top_k, len(sources))
    cos_max_inc = np.float32(math.cos(math.radians(options.max_incidence_deg)))
    baseline = max(np.linalg.norm(s.t) for s in sources)
    focal = float(max(K[0, 0], K[1, 1]))

    best = np.full((h, w), -np.inf, np.float32)
    best_n = np.zeros((h, w, 3), np.float32)
    best_d = np.zeros((h, w), np.float32)
    H0s = [s.K @ s.R @ Kinv for s in sources]
    if not options.sweep_exact_ncc:
        ref_norm = stats.normalized(ref_img)
        src_norm = [stats.normalized(s.image) for s in sources]
    for n, d_lo, d_hi in sweeps:
        n = n.astype(np.float64)
        a = (n[0] * rx + n[1] * ry + n[2]).astype(np.float32)  # n . ray (ray z = 1)
        usable = a >= cos_max_inc * ray_norm
        if not usable.any():
            continue
        # inverse plane distances: steps moving any pixel by at most sweep_step_px
        a_max = float(a[usable].max())
        inv_lo, inv_hi = 1.0 / d_hi, 1.0 / d_lo
        motion = focal * baseline * a_max * (inv_hi - inv_lo)
        num = int(np.clip(math.ceil(motion / options.sweep_step_px) + 1, 3, options.num_depths))
        inv_ds = np.linspace(inv_lo, inv_hi, num)
        step = inv_ds[1] - inv_ds[0]
        H1s = [np.outer(s.K @ s.t, Kinv.T @ n) for s in sources]

        dir_best = np.full((h, w), -np.inf, np.float32)
        dir_idx = np.zeros((h, w), np.int32)
        s_minus = np.full((h, w), np.nan, np.float32)
        s_plus = np.full((h, w), np.nan, np.float32)
        prev = np.full((h, w), np.nan, np.float32)
        for hi, inv_d in enumerate(inv_ds):
            z = np.float32(1.0 / inv_d) / a  # depth of each pixel's ray on this plane
            ok = usable & (z >= z_min) & (z <= z_max)
            top = _TopK((h, w), k)
            for si, (s, H0, H1) in enumerate(zip(sources, H0s, H1s, strict=True)):
                H = H0 + inv_d * H1
                if not options.sweep_exact_ncc:
                    # locally normalised images: correlation = window mean of the product;
                    # outside the source the border value 0 contributes nothing
                    warped = cv2.warpPerspective(
                        src_norm[si],
                        H,
                        (w, h),
                        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                        borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0.0,
                    )
                    warped *= ref_norm
                    ncc = stats.box(warped)
                    top.add(ncc)
                    continue
                # outside the source: the border value -1 (images are 0..1) marks the pixel
                # and spoils the NCC of windows that reach outside
                warped = cv2.warpPerspective(
                    s.image,
                    H,
                    (w, h),
                    flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=-1.0,
                )
                ncc = stats.ncc(warped)
                outside = warped < 0
                if H[2, 2] + min(0.0, H[2, 0] * (w - 1)) + min(0.0, H[2, 1] * (h - 1)) <= 0:
                    outside |= (H[2, 0] * xs + (H[2, 1] * ys + H[2, 2])) <= 0  # behind source
                ncc[outside] = -1.0
                top.add(ncc)
            score = top.mean()
            score[~ok] = -np.inf
            if hi > 0:
                np.copyto(s_plus, score, where=dir_idx == hi - 1)
            better = score > dir_best
            np.copyto(s_minus, prev, where=better)
            s_plus[better] = np.nan
            np.copyto(dir_best, score, where=better)
            dir_idx[better] = hi
            prev = score
        # sub-hypothesis refinement: parabola through the winner and its neighbours
        with np.errstate(invalid="ignore", divide="ignore"):
            denom = s_minus - 2 * dir_best + s_plus
            offset = 0.5 * (s_minus - s_plus) / denom
        offset = np.where(np.isfinite(offset) & (denom < 0), np.clip(offset, -0.5, 0.5), 0.0)
        inv_d_map = inv_ds[dir_idx] + offset * step
        take = dir_best > best
        best[take] = dir_best[take]
        best_n[take] = n.astype(np.float32)
        best_d[take] = (1.0 / inv_d_map[take]).astype(np.float32)
    best[~stats.textured] = -np.inf
    return best, best_n, best_d


# --------------------------------------------------------------------------------------------
# Full-resolution refinement (vectorised PatchMatch on per-pixel planes)


class _FieldScorer:
    """Scores per-pixel plane fields (n . X = d in the reference camera frame)."""

    def __init__(
        self,
        ref_img: F32,
        K: F64,
        sources: list[_Source],
        options: CpuStereoOptions,
        z_range: tuple[float, float],
    ) -> None:
        h, w = ref_img.shape
        self.shape = (h, w)
        self.stats = _RefStats(ref_img, options.window_radius, options.min_texture_std)
        Kinv = np.linalg.inv(K)
        xs = np.arange(w, dtype=np.float64)[None, :]
        ys = np.arange(h, dtype=np.float64)[:, None]
        self.rx = (Kinv[0, 0] * xs + Kinv[0, 2]).astype(np.float32)
        self.ry = (Kinv[1, 1] * ys + Kinv[1, 2]).astype(np.float32)
        self.ray_norm = np.sqrt(self.rx**2 + self.ry**2 + 1.0).astype(np.float32)
        self.cos_max_inc = np.float32(math.cos(math.radians(options.max_incidence_deg)))
        self.sources = sources
        self.k = _top_k(options.top_k, len(sources))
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
        top = _TopK(self.shape, self.k)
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


def _refine(
    scorer: _FieldScorer, n: F32, d: F32, iterations: int, rel_depth_step: float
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


def _tilt(scorer: _FieldScorer, n: F32, d: F32, axis: int, angle: float) -> tuple[F32, F32]:
    """Normals rotated about a camera axis, planes through the same pixel points."""
    z, _ = scorer.depth(n, d)
    n2 = n @ _rotation(axis, angle).T
    a2 = n2[..., 0] * scorer.rx + n2[..., 1] * scorer.ry + n2[..., 2]
    return n2.astype(np.float32), (z * a2).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Per-image driver


def _map_paths(workspace: Path, name: str, kind: str) -> tuple[Path, Path]:
    stereo = workspace / "stereo"
    return (
        stereo / "depth_maps" / f"{name}.{kind}.bin",
        stereo / "normal_maps" / f"{name}.{kind}.bin",
    )


def _colmap_ray_dot(K: F64, n: F32, shape: tuple[int, int]) -> F32:
    """n . ray for the rays COLMAP's MVS uses for pixel (row, col): K^-1 (col, row, 1)."""
    h, w = shape
    rx = ((np.arange(w) - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    ry = ((np.arange(h) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    return n[..., 0] * rx + n[..., 1] * ry + n[..., 2]


def _photometric(
    view: _View,
    src_views: list[_View],
    z_range: tuple[float, float],
    planes: list[tuple[F64, float, float]],
    cache: _ImageCache,
    options: CpuStereoOptions,
) -> tuple[F32, F32, dict[str, float]]:
    """Depth (COLMAP convention, 0 = invalid) and normal maps of one reference image."""
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    ref_full = cache.get(view.name, 1.0)
    h, w = ref_full.shape
    if (w, h) != (view.width, view.height):
        raise ValueError(f"{view.name}: image is {w}x{h}, model says {view.width}x{view.height}")
    rels = [_relative(view, s) for s in src_views]

    # coarse multi-direction plane sweep
    scale = float(options.coarse_scale)
    ref_c = cache.get(view.name, scale) if scale != 1.0 else ref_full
    hc, wc = ref_c.shape
    Kc = _index_K(view.K, wc / w, hc / h)
    srcs_c = []
    for s, (R, t) in zip(src_views, rels, strict=True):
        img = cache.get(s.name, scale) if scale != 1.0 else cache.get(s.name, 1.0)
        hs, ws = img.shape
        srcs_c.append(_Source(img, _index_K(s.K, ws / s.width, hs / s.height), R, t))
    sweeps = [(np.array([0.0, 0.0, 1.0]), z_range[0], z_range[1]), *planes]
    _, n_c, d_c = _plane_sweep(ref_c, Kc, srcs_c, sweeps, z_range, options)
    timing["sweep"] = time.perf_counter() - t0

    # full-resolution refinement
    t1 = time.perf_counter()
    n = cv2.resize(n_c, (w, h), interpolation=cv2.INTER_NEAREST)
    d = cv2.resize(d_c, (w, h), interpolation=cv2.INTER_NEAREST)
    bad = ~(d > 0)
    n[bad] = (0.0, 0.0, 1.0)
    d[bad] = np.float32(math.sqrt(z_range[0] * z_range[1]))
    K = _index_K(view.K, 1.0, 1.0)
    srcs = [
        _Source(cache.get(s.name, 1.0), _index_K(s.K, 1.0, 1.0), R, t)
        for s, (R, t) in zip(src_views, rels, strict=True)
    ]
    scorer = _FieldScorer(ref_full, K, srcs, options, z_range)
    baseline = float(np.median([np.linalg.norm(t) for _, t in rels]))
    z_typ = math.sqrt(z_range[0] * z_range[1])
    disparity = max(1.0, K[0, 0] * baseline / z_typ)
    score, n, d = _refine(scorer, n, d, options.refine_iterations, 1.0 / disparity)
    timing["refine"] = time.perf_counter() - t1

    valid = (score >= options.ncc_threshold) & scorer.stats.textured
    if options.normal_window_radius > 0:
        z, z_ok = scorer.depth(n, d)
        valid &= z_ok
        n_fit, fit_ok = _fit_normals(np.where(valid, z, 0.0), K, options.normal_window_radius)
        a_fit = n_fit[..., 0] * scorer.rx + n_fit[..., 1] * scorer.ry + n_fit[..., 2]
        fit_ok &= valid & (a_fit >= scorer.cos_max_inc * scorer.ray_norm)
        np.copyto(n, n_fit, where=fit_ok[..., None])
        np.copyto(d, (z * a_fit).astype(np.float32), where=fit_ok)  # same point, fitted plane
    a_colmap = _colmap_ray_dot(view.K, n, (h, w))
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(valid & (a_colmap > 0), d / a_colmap, 0.0).astype(np.float32)
    depth[~np.isfinite(depth)] = 0.0
    normals = np.where((depth > 0)[..., None], -n, 0.0).astype(np.float32)
    return depth, normals, timing


def _fit_normals(
    depth: F32, K: F64, radius: int, max_rel_rms: float = 0.002
) -> tuple[F32, NDArray[np.bool_]]:
    """Normals (pointing away from the camera) of planes fitted to a depth map (0 = invalid)
    over (2 radius + 1)^2 windows, and where the fit is good: inverse depth is affine in the
    pixel coordinates on a plane, so the fit is a weighted linear least-squares problem
    whose moments are separable filters; rejected where under a third of the window is
    valid or the RMS residual exceeds ``max_rel_rms`` of the inverse depth (two surfaces)."""
    valid = depth > 0
    w = valid.astype(np.float64)
    q = np.where(valid, 1.0 / np.where(valid, depth, 1.0), 0.0)
    off = np.arange(-radius, radius + 1, dtype=np.float64)
    one = np.ones_like(off)

    def filt(a: NDArray, kx: NDArray, ky: NDArray) -> NDArray:
        return cv2.sepFilter2D(a, cv2.CV_64F, kx, ky, borderType=cv2.BORDER_CONSTANT)

    wq = w * q
    s0, sq, sqq = filt(w, one, one), filt(wq, one, one), filt(wq * q, one, one)
    sx, sy = filt(w, off, one), filt(w, one, off)
    sxx, syy, sxy = filt(w, off * off, one), filt(w, one, off * off), filt(w, off, off)
    sxq, syq = filt(wq, off, one), filt(wq, one, off)
    # solve [[sxx sxy sx] [sxy syy sy] [sx sy s0]] (a b g) = (sxq syq sq) by cofactors
    c00 = syy * s0 - sy * sy
    c01 = sx * sy - sxy * s0
    c02 = sxy * sy - syy * sx
    c11 = sxx * s0 - sx * sx
    c12 = sxy * sx - sxx * sy
    c22 = sxx * syy - sxy * sxy
    det = sxx * c00 + sxy * c01 + sx * c02
    ok = valid & (s0 >= (2 * radius + 1) ** 2 / 3.0) & (np.abs(det) > 1e-12)
    det = np.where(ok, det, 1.0)
    a = (c00 * sxq + c01 * syq + c02 * sq) / det
    b = (c01 * sxq + c11 * syq + c12 * sq) / det
    g = (c02 * sxq + c12 * syq + c22 * sq) / det
    res = np.maximum(sqq - (a * sxq + b * syq + g * sq), 0.0) / np.where(ok, s0, 1.0)
    ok &= np.sqrt(res) <= max_rel_rms * np.abs(g)
    h, wd = depth.shape
    cols = np.arange(wd, dtype=np.float64)[None, :]
    rows = np.arange(h, dtype=np.float64)[:, None]
    n = np.stack(
        [a * K[0, 0], b * K[1, 1], g - a * (cols - K[0, 2]) - b * (rows - K[1, 2])], axis=-1
    )
    norm = np.linalg.norm(n, axis=-1)
    ok &= norm > 0
    n /= np.where(ok, norm, 1.0)[..., None]
    return n.astype(np.float32), ok


def _geometric_filter(
    view: _View,
    depth: F32,
    normals: F32,
    neighbours: list[tuple[_View, F32]],
    options: CpuStereoOptions,
) -> tuple[F32, F32]:
    """Keep depths consistent (forward-backward) with enough neighbour depth maps; all maps
    in COLMAP's MVS convention (pixel (row, col) <-> image point (col, row))."""
    h, w = depth.shape
    valid = depth > 0
    count = np.zeros((h, w), np.int32)
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    Kinv = np.linalg.inv(view.K)
    z = depth.astype(np.float64)
    X = np.stack(
        [(Kinv[0, 0] * cols + Kinv[0, 2]) * z, (Kinv[1, 1] * rows + Kinv[1, 2]) * z, z], axis=-1
    )
    for src, src_depth in neighbours:
        R, t = _relative(view, src)
        Xs = X @ R.T + t
        zs = Xs[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = src.K[0, 0] * Xs[..., 0] / zs + src.K[0, 2]
            v = src.K[1, 1] * Xs[..., 1] / zs + src.K[1, 2]
        hs, ws = src_depth.shape
        ok = valid & (zs > 0) & (u >= 0) & (v >= 0) & (u <= ws - 1) & (v <= hs - 1)
        uf = np.where(ok, u, 0).astype(np.float32)
        vf = np.where(ok, v, 0).astype(np.float32)
        d_lin = cv2.remap(src_depth, uf, vf, cv2.INTER_LINEAR)
        d_near = cv2.remap(src_depth, uf, vf, cv2.INTER_NEAREST)
        full = cv2.remap((src_depth > 0).astype(np.float32), uf, vf, cv2.INTER_LINEAR)
        ds = np.where(full > 0.999, d_lin, d_near).astype(np.float64)
        uu = np.where(full > 0.999, u, np.round(u))
        vv = np.where(full > 0.999, v, np.round(v))
        ok &= ds > 0
        Kis = np.linalg.inv(src.K)
        Xb = np.stack(
            [(Kis[0, 0] * uu + Kis[0, 2]) * ds, (Kis[1, 1] * vv + Kis[1, 2]) * ds, ds], axis=-1
        )
        Xr = (Xb - t) @ R  # back into the reference frame
        with np.errstate(divide="ignore", invalid="ignore"):
            ur = view.K[0, 0] * Xr[..., 0] / Xr[..., 2] + view.K[0, 2]
            vr = view.K[1, 1] * Xr[..., 1] / Xr[..., 2] + view.K[1, 2]
            reproj = np.hypot(ur - cols, vr - rows)
            rel = np.abs(zs - ds) / ds
        ok &= (reproj <= options.geom_max_reproj_px) & (rel <= options.geom_max_rel_depth_diff)
        count += ok
    keep = count >= options.geom_consistency_views
    return np.where(keep, depth, 0.0).astype(np.float32), np.where(
        keep[..., None], normals, 0.0
    ).astype(np.float32)


def run_cpu_stereo(
    workspace: Path,
    options: CpuStereoOptions,
    *,
    image_names: list[str] | None = None,
    resume: bool = False,
) -> list[str]:
    """Depth and normal maps for the images of an undistorted COLMAP workspace
    (``workspace/{images,sparse,stereo}``); writes ``stereo/{depth,normal}_maps/NAME.
    {photometric,geometric}.bin``. Processes ``image_names`` (default: the images listed in
    ``stereo/patch-match.cfg``, else all registered images); returns the names processed.

    Source views are chosen from the sparse model unless ``patch-match.cfg`` names them
    explicitly (``__auto__``/``__all__`` lines mean: choose). The geometric filter of an image
    uses its sources' photometric maps from this run or, for sources not processed now, from
    disk where they exist. Images without sparse points or sources get empty (all-zero) maps.

    With ``resume``, an image whose photometric depth and normal maps are already on disk is
    not matched again (each map is written atomically, so one that exists is whole; the caller
    makes sure they were made from this workspace with these options); the geometric filter
    always runs for every image.
    """
    workspace = Path(workspace)
    t_start = time.perf_counter()
    rec = pycolmap.Reconstruction(str(workspace / "sparse"))
    views = workspace_views(rec)
    by_name = {v.name: v for v in views}
    cfg = _read_patch_match_cfg(workspace)
    if image_names is None:
        image_names = [n for n in cfg if n in by_name] if cfg else [v.name for v in views]
    missing = [n for n in image_names if n not in by_name]
    if missing:
        raise KeyError(f"Images not registered in {workspace / 'sparse'}: {missing[:5]}")
    info = _sparse_info(rec, views, options)
    for name, explicit in cfg.items():
        if explicit and name in by_name:
            info.sources[by_name[name].index] = [
                by_name[s].index for s in explicit if s in by_name
            ][: options.num_source_images]
    cache = _ImageCache(workspace / "images", options.cache_mb * 2**20)
    prev_cv_threads = cv2.getNumThreads()
    workers = max(1, int(options.num_threads))
    cv2.setNumThreads(1 if workers > 1 else prev_cv_threads)

    def photometric(name: str) -> tuple[str, dict[str, float]]:
        dpath, npath = _map_paths(workspace, name, "photometric")
        if resume and dpath.is_file() and npath.is_file():
            return name, {"valid": float((read_array(dpath) > 0).mean()), "resumed": 1.0}
        v = by_name[name]
        srcs = [views[j] for j in info.sources[v.index]]
        z_range = info.depth_range[v.index]
        if z_range is None or not srcs:
            logger.warning(
                "%s: %s; writing empty maps",
                name,
                "no sparse points" if z_range is None else "no source images",
            )
            depth = np.zeros((v.height, v.width), np.float32)
            normals = np.zeros((v.height, v.width, 3), np.float32)
            timing: dict[str, float] = {}
        else:
            depth, normals, timing = _photometric(
                v, srcs, z_range, info.planes[v.index], cache, options
            )
        write_array(dpath, depth)
        write_array(npath, normals)
        timing["valid"] = float((depth > 0).mean())
        return name, timing

    depth_cache: dict[str, F32] = {}

    def load_depth(name: str) -> F32 | None:
        if name not in depth_cache:
            path = _map_paths(workspace, name, "photometric")[0]
            depth_cache[name] = read_array(path) if path.is_file() else None
        return depth_cache[name]

    def geometric(name: str) -> tuple[str, float]:
        v = by_name[name]
        dpath, npath = _map_paths(workspace, name, "photometric")
        depth, normals = read_array(dpath), read_array(npath)
        neighbours = []
        for j in info.sources[v.index]:
            sd = load_depth(views[j].name)
            if sd is not None:
                neighbours.append((views[j], sd))
        depth, normals = _geometric_filter(v, depth, normals, neighbours, options)
        gd, gn = _map_paths(workspace, name, "geometric")
        write_array(gd, depth)
        write_array(gn, normals)
        return name, float((depth > 0).mean())

    try:
        stats: dict[str, dict[str, float]] = {}
        with ThreadPoolExecutor(max_workers=workers) as pool:
            for name, timing in tqdm(
                pool.map(photometric, image_names),
                total=len(image_names),
                desc="cpu stereo",
                unit="image",
            ):
                stats[name] = timing
            # preload the neighbour maps serially (the dict is not locked), then filter
            for name in image_names:
                for j in info.sources[by_name[name].index]:
                    load_depth(views[j].name)
            for name, frac in tqdm(
                pool.map(geometric, image_names),
                total=len(image_names),
                desc="geometric filter",
                unit="image",
            ):
                stats[name]["geometric_valid"] = frac
    finally:
        cv2.setNumThreads(prev_cv_threads)
    if not options.write_photometric:
        for name in image_names:
            for p in _map_paths(workspace, name, "photometric"):
                p.unlink(missing_ok=True)
    elapsed = time.perf_counter() - t_start
    if stats:
        logger.info(
            "cpu stereo: %d images (%d resumed from disk) in %.1f s (%.2f s/image); valid "
            "pixels photometric %.1f%%, geometric %.1f%%",
            len(image_names),
            sum(int(s.get("resumed", 0)) for s in stats.values()),
            elapsed,
            elapsed / len(image_names),
            100 * np.mean([s["valid"] for s in stats.values()]),
            100 * np.mean([s["geometric_valid"] for s in stats.values()]),
        )
    return list(image_names)


# --------------------------------------------------------------------------------------------
# Fusion and the CUDA path


def fuse(workspace: Path, output: Path, options: pycolmap.StereoFusionOptions) -> Path:
    """COLMAP's stereo fusion of the geometric maps: writes ``output`` (PLY) and
    ``output.vis``; returns ``output``."""
    workspace, output = Path(workspace), Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(f".{output.name}.tmp.ply")
    pycolmap.stereo_fusion(
        output_path=str(tmp),
        workspace_path=str(workspace),
        input_type="geometric",
        options=options,
        output_type="PLY",
    )
    tmp_vis = Path(f"{tmp}.vis")
    if not tmp.is_file() or not tmp_vis.is_file():
        raise RuntimeError(f"stereo fusion wrote no {tmp} / {tmp_vis}")
    tmp_vis.replace(f"{output}.vis")
    tmp.replace(output)
    return output


def read_visibility(vis_path: Path) -> list[NDArray[np.uint32]]:
    """COLMAP's ``fused.ply.vis``: uint64 point count, then per point a uint32 count n and n
    uint32 image indices (positions in the workspace model's registered images)."""
    data = Path(vis_path).read_bytes()
    if len(data) < 8:
        raise ValueError(f"{vis_path}: truncated visibility file")
    (count,) = np.frombuffer(data[:8], "<u8")
    words = np.frombuffer(data, "<u4", offset=8)
    out = []
    pos = 0
    for _ in range(int(count)):
        if pos >= len(words):
            raise ValueError(f"{vis_path}: truncated after {len(out)} of {count} points")
        n = int(words[pos])
        out.append(words[pos + 1 : pos + 1 + n])
        pos += 1 + n
    if pos != len(words):
        raise ValueError(f"{vis_path}: {len(words) - pos} trailing words")
    return out


def read_fused_visibility(vis_path: Path, images_path: Path) -> list[list[str]]:
    """Per fused point, the names of the images whose depth maps made it: ``fused.ply.vis``
    (indices) with ``fused.ply.images.txt`` (one name per line, the index order), both as
    :func:`descloc.mvs.dense.reconstruct_dense` writes them.

    The ``.vis`` indices are positions in COLMAP's MVS model, i.e. in ``reg_image_ids()`` of
    the workspace's ``sparse/`` model as read from disk (ordered by image id, not by name);
    tested against the depth maps in ``tests/test_mvs.py``. The Reconstruction that
    ``pycolmap.stereo_fusion`` returns holds the fused points without tracks, so this file is
    the only record of a point's images."""
    images_path = Path(images_path)
    if not images_path.is_file():
        raise FileNotFoundError(f"No image list at {images_path}")
    names = images_path.read_text().split("\n")[:-1]
    out = []
    for idx in read_visibility(Path(vis_path)):
        if idx.size and int(idx.max()) >= len(names):
            raise ValueError(
                f"{vis_path}: image index {int(idx.max())} but {images_path} names "
                f"{len(names)} images"
            )
        out.append([names[int(k)] for k in idx])
    return out


def run_stereo(
    workspace: Path,
    options: CpuStereoOptions,
    *,
    backend: Literal["auto", "cuda", "cpu"] = "auto",
    image_names: Sequence[str] | None = None,
    resume: bool = False,
) -> list[str] | None:
    """Dense maps of a workspace with COLMAP's CUDA PatchMatch (``cuda``, or ``auto`` where
    pycolmap has CUDA) or :func:`run_cpu_stereo`. Returns the CPU backend's processed names,
    None for CUDA (it processes ``stereo/patch-match.cfg``). ``resume`` (CPU backend) keeps the
    photometric maps already on disk, see :func:`run_cpu_stereo`."""
    if backend not in ("auto", "cuda", "cpu"):
        raise ValueError(f"Unknown stereo backend {backend!r}")
    if backend == "cuda" or (backend == "auto" and pycolmap.has_cuda):
        pm = pycolmap.PatchMatchOptions(
            geom_consistency=True,
            window_radius=options.window_radius,
            min_triangulation_angle=options.min_triangulation_angle_deg,
            filter_min_num_consistent=options.geom_consistency_views,
            filter_geom_consistency_max_cost=options.geom_max_reproj_px,
        )
        logger.info("stereo: COLMAP PatchMatch (CUDA) on %s", workspace)
        pycolmap.patch_match_stereo(str(workspace), options=pm)
        return None
    return run_cpu_stereo(
        Path(workspace),
        options,
        image_names=list(image_names) if image_names is not None else None,
        resume=resume,
    )
