"""The undistorted workspace's views and what the sparse model tells about them.

:func:`workspace_views` lists the registered images in the order COLMAP's MVS indexes them
(:class:`View`: undistorted pinhole camera, ``cam_from_world`` pose). :func:`sparse_info`
picks each view's source views, depth range and dominant scene plane directions from the
sparse points (step 1 of :mod:`descloc.mvs.cpu_stereo`); ``stereo/patch-match.cfg`` may name
the sources instead (:func:`read_patch_match_cfg`). :class:`ImageCache` holds the decoded grey
images; :class:`Source` is a source view relative to a reference at one image scale.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import pycolmap
import scipy.sparse
from numpy.typing import NDArray
from scipy.spatial import cKDTree

if TYPE_CHECKING:
    from descloc.mvs.options import CpuStereoOptions

logger = logging.getLogger(__name__)

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# Workspace views and the sparse model


@dataclass(frozen=True)
class View:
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


def workspace_views(reconstruction: pycolmap.Reconstruction) -> list[View]:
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
            View(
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
class SparseInfo:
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


def sparse_info(
    rec: pycolmap.Reconstruction, views: list[View], options: CpuStereoOptions
) -> SparseInfo:
    """What the sparse model says of each of the ``views``: its source views (the most
    shared points seen at a wide enough angle, at most ``num_source_images``), its depth
    range (percentiles of its points' depths, widened by the margin) and the planes of its
    dominant directions to sweep.

    Long: one pass over the views that shares the sparse points' arrays: each view's source
    views, its depth range and its dominant planes.
    """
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

    info = SparseInfo(sources=[], depth_range=[], planes=[])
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


def read_patch_match_cfg(workspace: Path) -> dict[str, list[str] | None]:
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


class ImageCache:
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
# Source views relative to a reference


def index_K(K: F64, sx: float, sy: float) -> F64:
    """Intrinsics at an image scale in pixel-index coordinates (pixel (0, 0) centred at 0)."""
    Ks = np.array(K, np.float64)
    Ks[0] *= sx
    Ks[1] *= sy
    Ks[0, 2] -= 0.5
    Ks[1, 2] -= 0.5
    return Ks


@dataclass
class Source:
    """A source view relative to the reference at one scale."""

    image: F32
    K: F64  # index convention, this scale
    R: F64  # src_from_ref rotation
    t: F64  # src_from_ref translation


def relative(ref: View, src: View) -> tuple[F64, F64]:
    R = src.R @ ref.R.T
    return R, src.t - R @ ref.t
