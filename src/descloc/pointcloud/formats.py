"""Point-cloud input/output: :class:`PointCloud`, reading PLY/PCD (open3d), LAS/LAZ (laspy) and
E57 (pye57), writing binary PLY."""

from __future__ import annotations

import logging
import struct
from pathlib import Path
from typing import Any

import numpy as np

from descloc.errors import InputError, MissingInputError
from descloc.pointcloud.cloud import (
    PointCloud,
    colors_to_uint8,
    grey_from_intensity,
    import_optional,
    unreadable,
)
from descloc.pointcloud.survey import (
    E57_SUFFIXES,
    LAS_SUFFIXES,
    read_e57,
    read_las,
)
from descloc.utils.io import atomic_path

log = logging.getLogger(__name__)

OPEN3D_SUFFIXES = (".ply", ".pcd")
SUPPORTED_SUFFIXES = OPEN3D_SUFFIXES + LAS_SUFFIXES + E57_SUFFIXES

# write_ply stores float32 coordinates; warn when that moves a point by more than this.
FLOAT32_WARN_ERROR = 1e-3


# --------------------------------------------------------------------------- reading


def read_point_cloud(path: Path, *, keep_invalid: bool = False) -> PointCloud:
    """Read a .ply/.pcd (open3d), .las/.laz (laspy) or .e57 (pye57) file into a PointCloud
    of the file's coordinates (float64; :func:`read_point_cloud_from` for the details)."""
    cloud, origin = read_point_cloud_from(path, keep_invalid=keep_invalid)
    return PointCloud(cloud.points + origin, cloud.colors) if origin.any() else cloud


def read_point_cloud_from(
    path: Path, *, keep_invalid: bool = False
) -> tuple[PointCloud, np.ndarray]:
    """The cloud of a .ply/.pcd (open3d), .las/.laz (laspy) or .e57 (pye57) file as points
    relative to an origin, and that origin (float64 (3,)): the file's coordinates are
    ``points + origin``. A LAS file's origin is its header's offset and its points are its
    integers times its scale, exactly: survey coordinates are never formed as one large
    float, so a caller that moves them to a local frame (``points + (origin - offset)``)
    loses nothing. Other formats: origin 0.

    The file's header is checked before a library reads it (:func:`check_ply`,
    :func:`check_pcd`, :func:`las_layout`): a file that is empty, not of its suffix's format,
    shorter than its header says or without points is an :class:`InputError` of one line
    naming it, never a library's multi-line text, a huge allocation or garbage points.
    Points that are not finite (PLY/PCD NaN) are returned as they are. ``keep_invalid``: E57
    points flagged invalid (``cartesianInvalidState``) come back as NaN rows instead of being
    left out, so that a caller can count them with the other formats' NaN."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise InputError(
            f"{path}: unsupported point-cloud format {path.suffix!r} "
            f"(supported: {', '.join(SUPPORTED_SUFFIXES)})"
        )
    if not path.is_file():
        raise MissingInputError(f"point-cloud file not found: {path}")
    if path.stat().st_size == 0:
        raise unreadable(path, "the file is empty (0 bytes)")
    origin = np.zeros(3)
    if suffix in OPEN3D_SUFFIXES:
        cloud = _read_open3d(path)
    elif suffix in LAS_SUFFIXES:
        cloud, origin = read_las(path)
    else:
        cloud = read_e57(path, keep_invalid)
    if len(cloud) == 0:
        raise InputError(f"{path}: the file holds no points")
    log.info(
        "read %d points%s from %s",
        len(cloud),
        " with colours" if cloud.colors is not None else "",
        path,
    )
    return cloud, origin


HEADER_LIMIT = 1 << 20  # a PLY / PCD header longer than this is not one


def _head(path: Path) -> bytes:
    with open(path, "rb") as fh:
        return fh.read(HEADER_LIMIT)


def _lines_after(path: Path, start: int) -> int:
    """The number of text lines in ``path`` from byte ``start`` (an ASCII body)."""
    lines, last = 0, b"\n"
    with open(path, "rb") as fh:
        fh.seek(start)
        while block := fh.read(1 << 24):
            lines += block.count(b"\n")
            last = block[-1:]
    return lines + (last != b"\n")


PLY_TYPES = {
    "char": 1,
    "uchar": 1,
    "int8": 1,
    "uint8": 1,
    "short": 2,
    "ushort": 2,
    "int16": 2,
    "uint16": 2,
    "int": 4,
    "uint": 4,
    "int32": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}


def check_ply(path: Path) -> int:
    """The number of vertices ``path``'s PLY header gives, after checking that the header
    parses (magic, format, elements, properties, ``end_header``), that the vertices have x, y
    and z and that the file holds as many as it says; else an :class:`InputError`."""
    path = Path(path)
    size = path.stat().st_size
    head = _head(path)
    if head[:3] != b"ply" or head[3:4] not in (b"\n", b"\r"):
        raise unreadable(path, "not a PLY file (it does not start with a 'ply' line)")
    end = head.find(b"end_header")
    newline = head.find(b"\n", end) if end >= 0 else -1
    if newline < 0:
        raise unreadable(path, f"no end_header line in its first {len(head)} bytes")
    data_start = newline + 1
    fmt = None
    elements: list[list[Any]] = []  # [name, count, record size (None: has a list), properties]
    for number, line in enumerate(head[:end].decode("latin-1").splitlines()[1:], start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append([words[1], int(words[2]), 0, set()])
        elif words[0] == "property" and elements and len(words) >= 3:
            element = elements[-1]
            if words[1] == "list":
                element[2] = None
            elif words[1] in PLY_TYPES and len(words) == 3:
                if element[2] is not None:
                    element[2] += PLY_TYPES[words[1]]
                element[3].add(words[2])
            else:
                raise unreadable(path, f"header line {number} {line.strip()!r} is not a property")
        else:
            raise unreadable(path, f"header line {number} {line.strip()[:60]!r} is not PLY")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise unreadable(path, f"unknown PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise unreadable(path, "its header has no vertex element")
    before = elements[: names.index("vertex") + 1]
    _, count, record, properties = before[-1]
    if not {"x", "y", "z"} <= properties:
        raise unreadable(path, "its vertices have no x, y, z properties")
    if count == 0:
        return 0
    if fmt == "ascii":
        need = sum(e[1] for e in before)
        have = _lines_after(path, data_start)
        if have < need:
            raise unreadable(path, f"its header gives {count} vertices but {have} lines follow")
    elif all(e[2] is not None for e in before):
        need = sum(e[1] * e[2] for e in before)
        have = size - data_start
        if have < need:
            raise unreadable(
                path,
                f"its header gives {count} vertices of {record} bytes ({need} bytes) but "
                f"{have} bytes follow it",
            )
    return count


PCD_KEYS = (
    "VERSION",
    "FIELDS",
    "SIZE",
    "TYPE",
    "COUNT",
    "WIDTH",
    "HEIGHT",
    "VIEWPOINT",
    "POINTS",
    "DATA",
)


def check_pcd(path: Path) -> int:
    """The number of points ``path``'s PCD header gives, after checking that the header parses
    (FIELDS with x, y, z, SIZE, TYPE, COUNT, WIDTH x HEIGHT or POINTS, DATA) and that the file
    holds as many as it says; else an :class:`InputError`."""
    path = Path(path)
    size = path.stat().st_size
    head = _head(path)
    fields: dict[str, list[str]] = {}
    data_start = None
    pos = 0
    while pos < len(head):
        newline = head.find(b"\n", pos)
        if newline < 0:
            break
        words = head[pos:newline].decode("latin-1").split()
        pos = newline + 1
        if not words or words[0].startswith("#"):
            continue
        key = words[0].upper()
        if key not in PCD_KEYS:
            key = words[0][:20] if words[0].isascii() and words[0].isprintable() else None
            raise unreadable(
                path,
                f"not a PCD file ({f'header key {key!r}' if key else 'binary'} "
                "where its header should be)",
            )
        fields[key] = words[1:]
        if key == "DATA":
            data_start = pos
            break
    if data_start is None:
        raise unreadable(path, "not a PCD file (no DATA line in its header)")
    names = fields.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(names):
        raise unreadable(path, f"its FIELDS ({' '.join(names)}) have no x, y, z")
    sizes, counts = fields.get("SIZE", []), fields.get("COUNT", ["1"] * len(names))
    try:
        record = sum(int(s) * int(c) for s, c in zip(sizes, counts, strict=True))
        width, height = int(fields["WIDTH"][0]), int(fields.get("HEIGHT", ["1"])[0])
        count = int(fields["POINTS"][0]) if "POINTS" in fields else width * height
        data = fields["DATA"][0].lower()
    except (KeyError, IndexError, ValueError):
        raise unreadable(
            path,
            "its header's SIZE, COUNT, WIDTH, HEIGHT, POINTS or DATA "
            "is missing or does not match FIELDS",
        ) from None
    if count == 0:
        return 0
    need = count * record
    if data == "ascii":
        have = _lines_after(path, data_start)
        if have < count:
            raise unreadable(path, f"its header gives {count} points but {have} lines follow")
    elif data == "binary":
        if size - data_start < need:
            raise unreadable(
                path,
                f"its header gives {count} points of {record} bytes ({need} bytes) but "
                f"{size - data_start} bytes follow it",
            )
    elif data == "binary_compressed":
        with open(path, "rb") as fh:
            fh.seek(data_start)
            sizes_raw = fh.read(8)
        packed, unpacked = struct.unpack("<II", sizes_raw) if len(sizes_raw) == 8 else (-1, -1)
        if unpacked != need or data_start + 8 + packed > size:
            raise unreadable(
                path,
                f"its header gives {count} points of {record} bytes but its compressed "
                "data does not hold them",
            )
    else:
        raise unreadable(path, f"unknown PCD DATA {data!r}")
    return count


def _read_open3d(path: Path) -> PointCloud:
    """Read PLY/PCD with open3d's tensor reader, which keeps colours and extra attributes
    (the header checked first: open3d gives a file shorter than its header uninitialised
    memory as points, or nothing, with a warning only)."""
    import open3d as o3d

    count = check_ply(path) if path.suffix.lower() == ".ply" else check_pcd(path)
    if count == 0:
        return PointCloud(np.empty((0, 3)))
    pcd = o3d.t.io.read_point_cloud(str(path))
    n = len(pcd.point.positions) if "positions" in pcd.point else 0
    if n != count:
        raise unreadable(path, f"its header gives {count} points, open3d read {n}")
    points = pcd.point.positions.numpy().astype(np.float64)
    colors = None
    if "colors" in pcd.point:
        colors = colors_to_uint8(pcd.point.colors.numpy())
    elif "intensity" in pcd.point:
        colors = grey_from_intensity(pcd.point.intensity.numpy())
        log.info("%s has no colours; using grey levels from its intensity", path)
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


def write_point_cloud(path: Path, cloud: PointCloud, *, origin: Any = None) -> Path:
    """Write ``cloud`` atomically in the format of ``path``'s suffix: PLY (:func:`write_ply`),
    LAS/LAZ (laspy: point format 2 with 16-bit RGB, or 0 without colours, 0.1 mm scale; with
    ``origin``, the file's coordinates are ``cloud.points + origin``, its integers made from
    the points alone and ``origin`` added to its header's offset, exactly: the survey
    coordinates a LAS file holds without forming them as one large float) or E57
    (pye57: one scan with Cartesian coordinates and 8-bit colours; its coordinates, single
    precision, relative to the scan's pose: a translation to the rounded centre of
    :func:`~descloc.utils.frame.choose_offset`)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if len(cloud) == 0:
        raise ValueError(f"refusing to write an empty point cloud to {path}")
    if origin is not None and suffix not in LAS_SUFFIXES:
        cloud = PointCloud(cloud.points + np.asarray(origin, dtype=np.float64), cloud.colors)
    if suffix == ".ply":
        return write_ply(path, cloud)
    if suffix in LAS_SUFFIXES:
        laspy = import_optional("laspy", "laspy", "LAS/LAZ")
        header = laspy.LasHeader(point_format=2 if cloud.colors is not None else 0, version="1.2")
        low = np.floor(cloud.points.min(axis=0))
        header.offsets = low + (0.0 if origin is None else np.asarray(origin, dtype=np.float64))
        header.scales = np.full(3, 1e-4)
        las = laspy.LasData(header)
        ints = np.rint((cloud.points - low) / header.scales).astype(np.int32)
        las.X, las.Y, las.Z = ints.T
        if cloud.colors is not None:
            rgb16 = cloud.colors.astype(np.uint16) * 257  # 0..255 -> 0..65535
            las.red, las.green, las.blue = rgb16.T
        with atomic_path(path) as tmp:
            las.write(str(tmp), do_compress=suffix == ".laz")
    elif suffix in E57_SUFFIXES:
        from descloc.utils.frame import choose_offset

        pye57 = import_optional("pye57", "pye57", "E57")
        # pye57 stores coordinates in single precision (0.5 m at 5.4e6 m): they are written
        # relative to the scan's pose, a translation to the rounded centre kept in double
        translation = choose_offset(cloud.points)
        local = cloud.points - translation
        data = {
            "cartesianX": np.ascontiguousarray(local[:, 0]),
            "cartesianY": np.ascontiguousarray(local[:, 1]),
            "cartesianZ": np.ascontiguousarray(local[:, 2]),
        }
        if cloud.colors is not None:
            for i, name in enumerate(("colorRed", "colorGreen", "colorBlue")):
                data[name] = np.ascontiguousarray(cloud.colors[:, i])
        with atomic_path(path) as tmp:
            e57 = pye57.E57(str(tmp), mode="w")
            try:
                identity = np.array([1.0, 0.0, 0.0, 0.0])
                e57.write_scan_raw(data, rotation=identity, translation=translation)
            finally:
                e57.close()
    else:
        raise ValueError(f"{path}: cannot write {suffix} (one of .ply, .las, .laz, .e57)")
    log.info("wrote %d points to %s", len(cloud), path)
    return path
