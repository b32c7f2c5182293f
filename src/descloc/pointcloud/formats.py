"""Point-cloud input/output: :class:`PointCloud`, reading PLY/PCD (open3d), LAS/LAZ (laspy) and
E57 (pye57), writing binary PLY."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from descloc.utils.io import atomic_path

log = logging.getLogger(__name__)

OPEN3D_SUFFIXES = (".ply", ".pcd")
LAS_SUFFIXES = (".las", ".laz")
E57_SUFFIXES = (".e57",)
SUPPORTED_SUFFIXES = OPEN3D_SUFFIXES + LAS_SUFFIXES + E57_SUFFIXES

# write_ply stores float32 coordinates; warn when that moves a point by more than this.
FLOAT32_WARN_ERROR = 1e-3


@dataclass
class PointCloud:
    """A point cloud: (N, 3) float64 points and optional (N, 3) uint8 RGB colours."""

    points: np.ndarray
    colors: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Coerce points to float64 and check that colours match them in shape and range."""
        points = np.ascontiguousarray(self.points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {points.shape}")
        self.points = points
        if self.colors is not None:
            colors = np.asarray(self.colors)
            if colors.shape != points.shape:
                raise ValueError(
                    f"colors must have shape {points.shape} like the points, got {colors.shape}"
                )
            if colors.dtype != np.uint8:
                if not np.issubdtype(colors.dtype, np.integer):
                    raise TypeError(f"colors must be uint8 RGB, got dtype {colors.dtype}")
                if colors.size and (colors.min() < 0 or colors.max() > 255):
                    raise ValueError("colors must lie in 0..255")
            self.colors = np.ascontiguousarray(colors, dtype=np.uint8)

    def __len__(self) -> int:
        """Number of points."""
        return int(self.points.shape[0])

    def subset(self, mask_or_index: np.ndarray | Sequence[int] | Sequence[bool]) -> PointCloud:
        """The cloud restricted to a boolean mask (length N) or an integer index array."""
        sel = np.asarray(mask_or_index)
        if sel.dtype == np.bool_:
            if sel.shape != (len(self),):
                raise ValueError(f"boolean mask has shape {sel.shape}, expected ({len(self)},)")
        elif sel.size == 0:
            sel = sel.astype(np.intp)
        elif not np.issubdtype(sel.dtype, np.integer):
            raise TypeError(f"subset needs a boolean mask or integer indices, got {sel.dtype}")
        colors = None if self.colors is None else self.colors[sel]
        return PointCloud(self.points[sel], colors)


# --------------------------------------------------------------------------- reading


def read_point_cloud(path: Path) -> PointCloud:
    """Read a .ply/.pcd (open3d), .las/.laz (laspy) or .e57 (pye57) file into a PointCloud."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise ValueError(
            f"unsupported point-cloud format {path.suffix!r} for {path} "
            f"(supported: {', '.join(SUPPORTED_SUFFIXES)})"
        )
    if not path.is_file():
        raise FileNotFoundError(f"point-cloud file not found: {path}")
    if suffix in OPEN3D_SUFFIXES:
        cloud = _read_open3d(path)
    elif suffix in LAS_SUFFIXES:
        cloud = _read_las(path)
    else:
        cloud = _read_e57(path)
    if len(cloud) == 0:
        raise ValueError(f"point cloud is empty: {path}")
    log.info(
        "read %d points%s from %s",
        len(cloud),
        " with colours" if cloud.colors is not None else "",
        path,
    )
    return cloud


def _colors_to_uint8(values: np.ndarray) -> np.ndarray:
    """Map colour values to uint8: floats in [0, 1] or 8/16-bit integers (8-bit kept as is)."""
    values = np.asarray(values)
    if values.dtype == np.uint8:
        return values
    if values.size == 0:
        return values.astype(np.uint8)
    if np.issubdtype(values.dtype, np.floating):
        vmax = float(np.nanmax(values))
        scale = 255.0 if vmax <= 1.0 else (1.0 if vmax <= 255.0 else 255.0 / 65535.0)
        return np.clip(np.rint(np.nan_to_num(values) * scale), 0, 255).astype(np.uint8)
    if int(values.max()) <= 255:  # 8-bit values stored in a wider field (common in LAS)
        return np.clip(values, 0, 255).astype(np.uint8)
    return np.clip(np.rint(values.astype(np.float64) / 257.0), 0, 255).astype(np.uint8)


def _grey_from_intensity(intensity: np.ndarray) -> np.ndarray:
    """Grey uint8 RGB from intensity: range [0,1], [0,255] or [0,65535], else scaled by the max."""
    values = np.nan_to_num(np.asarray(intensity, dtype=np.float64).reshape(-1))
    vmax = float(values.max()) if values.size else 0.0
    top = next((t for t in (1.0, 255.0, 65535.0) if vmax <= t), vmax)
    grey = np.clip(np.rint(values / top * 255.0), 0, 255).astype(np.uint8)
    return np.repeat(grey[:, None], 3, axis=1)


def _read_open3d(path: Path) -> PointCloud:
    """Read PLY/PCD with open3d's tensor reader, which keeps colours and extra attributes."""
    import open3d as o3d

    pcd = o3d.t.io.read_point_cloud(str(path))
    if "positions" not in pcd.point:
        return PointCloud(np.empty((0, 3)))
    points = pcd.point.positions.numpy().astype(np.float64)
    colors = None
    if "colors" in pcd.point:
        colors = _colors_to_uint8(pcd.point.colors.numpy())
    elif "intensity" in pcd.point:
        colors = _grey_from_intensity(pcd.point.intensity.numpy())
        log.info("%s has no colours; using grey levels from its intensity", path)
    return PointCloud(points, colors)


def _import_optional(module: str, package: str, fmt: str) -> Any:
    """Import an optional reader module, or raise ImportError naming the package to install."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"reading {fmt} point clouds needs the '{package}' package: pip install {package}"
        ) from exc


def _read_las(path: Path) -> PointCloud:
    """Read LAS/LAZ with laspy: scaled x, y, z and RGB (16-bit scaled to 8-bit) if present."""
    laspy = _import_optional("laspy", "laspy", "LAS/LAZ")
    if path.suffix.lower() == ".laz" and not laspy.LazBackend.detect_available():
        raise ImportError(
            f"reading LAZ file {path} needs a LAZ backend: pip install lazrs (or laszip)"
        )
    las = laspy.read(str(path))
    points = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    names = set(las.point_format.dimension_names)
    colors = None
    if {"red", "green", "blue"} <= names:
        rgb = np.column_stack([np.asarray(las.red), np.asarray(las.green), np.asarray(las.blue)])
        colors = _colors_to_uint8(rgb)
    return PointCloud(points, colors)


def _e57_uint8_colours(libe57: Any, header: Any) -> bool:
    """Whether an E57 scan stores colorRed/Green/Blue as integers within 0..255."""
    proto = libe57.StructureNode(header.points.prototype())
    for name in ("colorRed", "colorGreen", "colorBlue"):
        if not proto.isDefined(name):
            return False
        node = proto.get(name)
        if node.type() != libe57.E57_INTEGER:
            return False
        integer = libe57.IntegerNode(node)
        if integer.minimum() < 0 or integer.maximum() > 255:
            return False
    return True


def _read_e57(path: Path) -> PointCloud:
    """Read every scan of an E57 file with pye57, each moved by its pose, and concatenate them."""
    pye57 = _import_optional("pye57", "pye57", "E57")
    from pye57 import libe57

    all_points: list[np.ndarray] = []
    all_colors: list[np.ndarray | None] = []
    e57 = pye57.E57(str(path))
    try:
        for index in range(e57.scan_count):
            header = e57.get_header(index)
            with_colors = _e57_uint8_colours(libe57, header)
            if not with_colors and "colorRed" in header.point_fields:
                log.warning(
                    "%s scan %d: colours are not 8-bit integers; reading its geometry only",
                    path,
                    index,
                )
            # transform=True applies the scan's pose (rotation + translation) when it has one;
            # ignore_missing_fields lets scans without a cartesianInvalidState field through
            data = e57.read_scan(
                index, colors=with_colors, transform=True, ignore_missing_fields=True
            )
            xyz = np.column_stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]])
            all_points.append(xyz.astype(np.float64))
            if with_colors:
                rgb = np.column_stack([data["colorRed"], data["colorGreen"], data["colorBlue"]])
                all_colors.append(rgb.astype(np.uint8))
            else:
                all_colors.append(None)
            log.debug("%s scan %d: %d points", path, index, len(xyz))
    finally:
        e57.close()
    if not all_points:
        return PointCloud(np.empty((0, 3)))
    points = np.concatenate(all_points, axis=0)
    colors = None
    if all(c is not None for c in all_colors):
        colors = np.concatenate(all_colors, axis=0)  # type: ignore[arg-type]
    elif any(c is not None for c in all_colors):
        log.warning("%s: only some scans have colours; dropping colours for all", path)
    return PointCloud(points, colors)


# --------------------------------------------------------------------------- writing


def write_ply(path: Path, cloud: PointCloud) -> Path:
    """Write a binary little-endian PLY (float32 xyz, uint8 rgb when present) atomically."""
    path = Path(path)
    if len(cloud) == 0:
        raise ValueError(f"refusing to write an empty point cloud to {path}")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cloud.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(len(cloud), dtype=np.dtype(fields))
    xyz32 = cloud.points.astype(np.float32)
    error = float(np.abs(xyz32.astype(np.float64) - cloud.points).max())
    if error > FLOAT32_WARN_ERROR:
        log.warning(
            "%s: float32 coordinates move points by up to %.3g (shift the cloud nearer the origin)",
            path,
            error,
        )
    vertices["x"], vertices["y"], vertices["z"] = xyz32.T
    if cloud.colors is not None:
        vertices["red"], vertices["green"], vertices["blue"] = cloud.colors.T
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(cloud)}"]
    header += ["property float x", "property float y", "property float z"]
    if cloud.colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(vertices.tobytes())
    log.info("wrote %d points to %s", len(cloud), path)
    return path


def write_point_cloud(path: Path, cloud: PointCloud) -> Path:
    """Write ``cloud`` atomically in the format of ``path``'s suffix: PLY (:func:`write_ply`),
    LAS/LAZ (laspy: point format 2 with 16-bit RGB, or 0 without colours, 0.1 mm scale) or E57
    (pye57: one scan with Cartesian coordinates and 8-bit colours)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if len(cloud) == 0:
        raise ValueError(f"refusing to write an empty point cloud to {path}")
    if suffix == ".ply":
        return write_ply(path, cloud)
    if suffix in LAS_SUFFIXES:
        laspy = _import_optional("laspy", "laspy", "LAS/LAZ")
        header = laspy.LasHeader(point_format=2 if cloud.colors is not None else 0, version="1.2")
        header.offsets = np.floor(cloud.points.min(axis=0))
        header.scales = np.full(3, 1e-4)
        las = laspy.LasData(header)
        las.x, las.y, las.z = cloud.points.T
        if cloud.colors is not None:
            rgb16 = cloud.colors.astype(np.uint16) * 257  # 0..255 -> 0..65535
            las.red, las.green, las.blue = rgb16.T
        with atomic_path(path) as tmp:
            las.write(str(tmp), do_compress=suffix == ".laz")
    elif suffix in E57_SUFFIXES:
        pye57 = _import_optional("pye57", "pye57", "E57")
        data = {
            "cartesianX": cloud.points[:, 0],
            "cartesianY": cloud.points[:, 1],
            "cartesianZ": cloud.points[:, 2],
        }
        if cloud.colors is not None:
            for i, name in enumerate(("colorRed", "colorGreen", "colorBlue")):
                data[name] = np.ascontiguousarray(cloud.colors[:, i])
        with atomic_path(path) as tmp:
            e57 = pye57.E57(str(tmp), mode="w")
            try:
                e57.write_scan_raw(data)
            finally:
                e57.close()
    else:
        raise ValueError(f"{path}: cannot write {suffix} (one of .ply, .las, .laz, .e57)")
    log.info("wrote %d points to %s", len(cloud), path)
    return path
