"""The 3D feature stage: keypoints (3D SIFT or Harris 3D) and RIFT descriptors on the dense map.

Scales and radii are multiples of a unit u (docs/conventions.md): by default
(``units="spacing"``) the map's median nearest-neighbour spacing h; with ``"footprint"``
``footprint_factor`` times the train photos' SIFT pixel footprint
(:mod:`descloc.features3d.footprint`), about the spacing a map made at the SIFT images'
resolution has, so the lengths follow what the photos see and not the map's density; with
``"absolute"`` the map's units."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from descloc.features3d.gradient import intensity_from_rgb, intensity_gradient
from descloc.features3d.neighbours import workers
from descloc.features3d.rift import rift_descriptors
from descloc.features3d.sift3d import Sift3DOptions, sift3d_keypoints
from descloc.pointcloud.filters import median_spacing
from descloc.pointcloud.formats import PointCloud
from descloc.utils.frame import as_float32_local
from descloc.utils.io import write_npz

logger = logging.getLogger(__name__)

Detector = Literal["sift3d", "harris3d"]
Descriptor = Literal["rift"]
# footprint: lengths are multiples of footprint_factor x the SIFT pixel footprint; spacing:
# multiples of h; absolute: map units
Units = Literal["footprint", "spacing", "absolute"]
FEATURES3D_VERSION = 2  # 2: the unit of the lengths (meta unit, footprint)


@dataclass(kw_only=True)
class Features3DOptions:
    """Options of :func:`compute_features3d`; lengths in units of h unless ``units`` is absolute."""

    detector: Detector = "sift3d"
    descriptor: Descriptor = "rift"
    units: Units = "spacing"  # the unit u of the lengths below (module docstring)
    footprint_factor: float = 1.4  # footprint: u is this many SIFT pixel footprints
    spacing: float | None = None  # h itself; None: the map's median nearest-neighbour spacing
    sift_min_scale: float = 2.0  # 3D SIFT s0
    sift_octaves: int = 4
    sift_scales_per_octave: int = 4
    sift_min_contrast: float = 0.003  # on 0..1 intensity
    harris_radius: float = 4.0  # Harris 3D neighbourhood (normals and their covariance)
    harris_threshold: float = 1e-4  # Harris response threshold
    gradient_radius: float = 3.0  # intensity gradient (and normal) neighbourhood
    rift_radius: float = 8.0
    rift_distance_bins: int = 4
    rift_gradient_bins: int = 8

    def __post_init__(self) -> None:
        if self.detector not in ("sift3d", "harris3d"):
            raise ValueError(f"Unknown 3D detector: {self.detector!r}")
        if self.descriptor != "rift":
            raise ValueError(f"Unknown 3D descriptor: {self.descriptor!r}")
        if self.units not in get_args(Units):
            raise ValueError(f"Unknown units: {self.units!r} (footprint, spacing or absolute)")
        if not self.footprint_factor > 0:
            raise ValueError("features3d.footprint_factor must be positive")
        for name in ("sift_min_scale", "harris_radius", "gradient_radius", "rift_radius"):
            if getattr(self, name) <= 0:
                raise ValueError(f"features3d.{name} must be positive, got {getattr(self, name)}")


@dataclass
class Features3D:
    """3D keypoints of a map: (K, 3) float32 positions (the map's local frame, where float32
    is exact enough: utils/frame.py), (K,) float32 scales (detector units:
    SIFT sigma, Harris radius), (K, D) float32 unit-norm descriptors, and how they were made."""

    points3D: np.ndarray
    scales: np.ndarray
    descriptors: np.ndarray
    meta: dict[str, Any]

    def __len__(self) -> int:
        return int(self.points3D.shape[0])


def length_unit(options: Features3DOptions, h: float, footprint: float | None) -> float:
    """u: what the options' lengths are multiples of (map units)."""
    if options.units == "spacing":
        return h
    if options.units == "absolute":
        return 1.0
    if footprint is None or not (np.isfinite(footprint) and footprint > 0):
        raise ValueError(
            f"features3d.units footprint needs the SIFT pixel footprint, got {footprint}"
        )
    return options.footprint_factor * footprint


def _lengths(options: Features3DOptions, k: float) -> dict[str, float]:
    return {
        "sift_min_scale": options.sift_min_scale * k,
        "harris_radius": options.harris_radius * k,
        "gradient_radius": options.gradient_radius * k,
        "rift_radius": options.rift_radius * k,
    }


def _detect(
    cloud: PointCloud, intensity: np.ndarray, options: Features3DOptions, lengths: dict
) -> tuple[np.ndarray, np.ndarray]:
    if options.detector == "sift3d":
        return sift3d_keypoints(
            cloud.points,
            intensity,
            Sift3DOptions(
                min_scale=lengths["sift_min_scale"],
                n_octaves=options.sift_octaves,
                n_scales_per_octave=options.sift_scales_per_octave,
                min_contrast=options.sift_min_contrast,
            ),
        )
    from descloc.features3d.harris3d import Harris3DOptions, harris3d_keypoints

    pos, _response = harris3d_keypoints(
        cloud.points,
        None,
        Harris3DOptions(radius=lengths["harris_radius"], threshold=options.harris_threshold),
    )
    return pos, np.full(pos.shape[0], lengths["harris_radius"], dtype=np.float32)


def compute_features3d(
    cloud: PointCloud, options: Features3DOptions, *, footprint: float | None = None
) -> Features3D:
    """Keypoints and RIFT descriptors of a coloured cloud (intensity = PCL's RGB luma / 255);
    ``footprint`` (map units per SIFT pixel) is needed with ``units="footprint"``."""
    if cloud.colors is None:
        raise ValueError("3D features need a coloured map (RIFT describes intensity)")
    t0 = time.perf_counter()
    h = options.spacing if options.spacing is not None else median_spacing(cloud.points)
    unit = length_unit(options, h, footprint)
    lengths = _lengths(options, unit)
    intensity = intensity_from_rgb(cloud.colors) / np.float32(255)
    pos, scales = _detect(cloud, intensity, options, lengths)
    # a keypoint found at several levels of one octave is one physical point: keep the first
    _, first = np.unique(pos, axis=0, return_index=True)
    first = np.sort(first)
    duplicates = int(pos.shape[0] - first.size)
    pos, scales = pos[first], scales[first]
    t1 = time.perf_counter()
    from scipy.spatial import cKDTree

    tree = cKDTree(cloud.points)
    near = tree.query_ball_point(pos.astype(np.float64), lengths["rift_radius"], workers=workers())
    support = np.unique(np.concatenate([np.asarray(n, dtype=np.int64) for n in near] or [[]]))
    grads = intensity_gradient(
        cloud.points, None, intensity, radius=lengths["gradient_radius"], at=support, tree=tree
    )
    grads = np.where(np.isfinite(grads), grads, 0.0)  # PCL: NaN gradients add nothing
    t2 = time.perf_counter()
    desc = rift_descriptors(
        cloud.points,
        grads,
        pos,
        radius=lengths["rift_radius"],
        n_distance_bins=options.rift_distance_bins,
        n_gradient_bins=options.rift_gradient_bins,
        tree=tree,
    ).astype(np.float32)
    t3 = time.perf_counter()
    meta = {
        "version": FEATURES3D_VERSION,
        "options": asdict(options),
        "spacing": float(h),
        "footprint": None if footprint is None else float(footprint),
        "unit": float(unit),  # what the options' lengths are multiples of (map units)
        "lengths": lengths,
        "map_points": len(cloud),
        "keypoints": int(pos.shape[0]),
        "duplicate_keypoints_removed": duplicates,
        "gradient_points": int(support.size),
        "seconds": {"detect": t1 - t0, "gradient": t2 - t1, "descriptor": t3 - t2},
    }
    logger.info(
        "%s+%s: %d keypoints on %d points (h %.4g, unit %.4g); detect %.1f s, gradient %.1f s, "
        "rift %.1f s",
        options.detector,
        options.descriptor,
        pos.shape[0],
        len(cloud),
        h,
        unit,
        t1 - t0,
        t2 - t1,
        t3 - t2,
    )
    points = as_float32_local(pos, "the map's 3D keypoints")
    return Features3D(points, scales.astype(np.float32), desc, meta)


def write_features3d(path: Path, features: Features3D) -> Path:
    """``{detector}_{descriptor}.npz``: points3D, scales, descriptors, meta (JSON text)."""
    return write_npz(
        path,
        points3D=features.points3D,
        scales=features.scales,
        descriptors=features.descriptors,
        meta=np.array(json.dumps(features.meta)),
    )


def read_features3d(path: Path) -> Features3D:
    """Read what :func:`write_features3d` wrote; a clear error for a file of another kind."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"No 3D features at {path}")
    with np.load(path, allow_pickle=False) as z:
        missing = {"points3D", "scales", "descriptors", "meta"} - set(z.files)
        if missing:
            raise ValueError(f"{path}: not a 3D feature file (missing {sorted(missing)})")
        return Features3D(z["points3D"], z["scales"], z["descriptors"], json.loads(str(z["meta"])))


def features3d_options(
    params: Mapping[str, Any], *, detector: str, descriptor: str
) -> Features3DOptions:
    """Features3DOptions from a dataset's validated ``params`` (section features3d)."""
    f = dict(params["features3d"])
    f.pop("detector", None)
    f.pop("descriptor", None)
    return Features3DOptions(detector=detector, descriptor=descriptor, **f)  # type: ignore[arg-type]


__all__ = [
    "Features3D",
    "Features3DOptions",
    "Units",
    "compute_features3d",
    "features3d_options",
    "length_unit",
    "read_features3d",
    "write_features3d",
]
