"""Point-cloud input/output: :class:`PointCloud`, reading PLY/PCD (open3d), LAS/LAZ (laspy) and
E57 (pye57), writing binary PLY."""

from __future__ import annotations

import logging
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from descloc.errors import InputError, MissingInputError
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
        raise _unreadable(path, "the file is empty (0 bytes)")
    origin = np.zeros(3)
    if suffix in OPEN3D_SUFFIXES:
        cloud = _read_open3d(path)
    elif suffix in LAS_SUFFIXES:
        cloud, origin = _read_las(path)
    else:
        cloud = _read_e57(path, keep_invalid)
    if len(cloud) == 0:
        raise InputError(f"{path}: the file holds no points")
    log.info(
        "read %d points%s from %s",
        len(cloud),
        " with colours" if cloud.colors is not None else "",
        path,
    )
    return cloud, origin


def _unreadable(path: Path, reason: str) -> InputError:
    """The one-line error for a file that cannot be read: its name, its format, why."""
    fmt = path.suffix.lower().lstrip(".").upper()
    return InputError(f"{path}: cannot read this {fmt} file: {reason}")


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
        raise _unreadable(path, "not a PLY file (it does not start with a 'ply' line)")
    end = head.find(b"end_header")
    newline = head.find(b"\n", end) if end >= 0 else -1
    if newline < 0:
        raise _unreadable(path, f"no end_header line in its first {len(head)} bytes")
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
                raise _unreadable(path, f"header line {number} {line.strip()!r} is not a property")
        else:
            raise _unreadable(path, f"header line {number} {line.strip()[:60]!r} is not PLY")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _unreadable(path, f"unknown PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise _unreadable(path, "its header has no vertex element")
    before = elements[: names.index("vertex") + 1]
    _, count, record, properties = before[-1]
    if not {"x", "y", "z"} <= properties:
        raise _unreadable(path, "its vertices have no x, y, z properties")
    if count == 0:
        return 0
    if fmt == "ascii":
        need = sum(e[1] for e in before)
        have = _lines_after(path, data_start)
        if have < need:
            raise _unreadable(path, f"its header gives {count} vertices but {have} lines follow")
    elif all(e[2] is not None for e in before):
        need = sum(e[1] * e[2] for e in before)
        have = size - data_start
        if have < need:
            raise _unreadable(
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
            raise _unreadable(
                path,
                f"not a PCD file ({f'header key {key!r}' if key else 'binary'} "
                "where its header should be)",
            )
        fields[key] = words[1:]
        if key == "DATA":
            data_start = pos
            break
    if data_start is None:
        raise _unreadable(path, "not a PCD file (no DATA line in its header)")
    names = fields.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(names):
        raise _unreadable(path, f"its FIELDS ({' '.join(names)}) have no x, y, z")
    sizes, counts = fields.get("SIZE", []), fields.get("COUNT", ["1"] * len(names))
    try:
        record = sum(int(s) * int(c) for s, c in zip(sizes, counts, strict=True))
        width, height = int(fields["WIDTH"][0]), int(fields.get("HEIGHT", ["1"])[0])
        count = int(fields["POINTS"][0]) if "POINTS" in fields else width * height
        data = fields["DATA"][0].lower()
    except (KeyError, IndexError, ValueError):
        raise _unreadable(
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
            raise _unreadable(path, f"its header gives {count} points but {have} lines follow")
    elif data == "binary":
        if size - data_start < need:
            raise _unreadable(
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
            raise _unreadable(
                path,
                f"its header gives {count} points of {record} bytes but its compressed "
                "data does not hold them",
            )
    else:
        raise _unreadable(path, f"unknown PCD DATA {data!r}")
    return count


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
        raise _unreadable(path, f"its header gives {count} points, open3d read {n}")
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


# point record sizes of LAS point formats 0-10, and header sizes of LAS 1.0-1.4
LAS_RECORD_SIZES = {0: 20, 1: 28, 2: 26, 3: 34, 4: 57, 5: 63, 6: 30, 7: 36, 8: 38, 9: 59, 10: 67}
LAS_HEADER_SIZES = {0: 227, 1: 227, 2: 227, 3: 235, 4: 375}
LAS_VLR_HEADER, LAS_EVLR_HEADER = 54, 60
LAS_CHUNK = 1_000_000  # points decoded at a time
PROJECTION_VLRS = "LASF_Projection"  # the VLRs (and EVLRs) of a LAS file's CRS


@dataclass(frozen=True)
class LasLayout:
    """What :func:`las_layout` read of a LAS/LAZ header, checked against the file."""

    version: tuple[int, int]
    points: int
    record_length: int
    compressed: bool
    projection: tuple[tuple[int, bytes], ...]  # (record id, data) of the LASF_Projection (E)VLRs


def las_layout(path: Path) -> LasLayout:
    """The header of the LAS/LAZ file ``path``, read with :mod:`struct` and checked before
    laspy sees it: signature, version, header size, offset to point data, the VLRs (count
    and lengths, walked within the space before the point data), point format and record
    length, and for an uncompressed file point count x record length within the file. A
    header laspy would trust into a 16 GB allocation or a loop over 4 billion VLRs (bytes
    100-120 overwritten, say) is an :class:`InputError` naming the file and the value."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(max(LAS_HEADER_SIZES.values()))
        if len(head) < LAS_HEADER_SIZES[0]:
            raise _unreadable(path, f"the file is too short for a LAS header ({size} bytes)")
        if head[:4] != b"LASF":
            raise _unreadable(path, f"no LAS signature (it starts with {head[:4]!r})")
        major, minor = head[24], head[25]
        if major != 1 or minor not in LAS_HEADER_SIZES:
            raise _unreadable(path, f"unknown LAS version {major}.{minor}")
        header_size, offset, n_vlrs = struct.unpack_from("<HII", head, 94)
        format_id, record_length, count = struct.unpack_from("<BHI", head, 104)
        least = LAS_HEADER_SIZES[minor]
        if not least <= header_size <= size:
            raise _unreadable(
                path,
                f"header size {header_size} (LAS {major}.{minor}: at least "
                f"{least}, within the file's {size} bytes)",
            )
        if not header_size <= offset <= size:
            raise _unreadable(
                path,
                f"offset to point data {offset} lies outside the file ({header_size} to {size})",
            )
        room = offset - header_size
        if n_vlrs * LAS_VLR_HEADER > room:
            raise _unreadable(
                path,
                f"its header gives {n_vlrs} VLRs, more than the {room} "
                "bytes between the header and the point data hold",
            )
        point_format, compressed = format_id & 0x3F, bool(format_id & 0x80)
        if point_format not in LAS_RECORD_SIZES:
            raise _unreadable(path, f"unknown point format {point_format}")
        if record_length < LAS_RECORD_SIZES[point_format]:
            raise _unreadable(
                path,
                f"point record length {record_length}, less than point "
                f"format {point_format}'s {LAS_RECORD_SIZES[point_format]} "
                "bytes",
            )
        evlr_start = n_evlrs = 0
        if minor >= 4:
            evlr_start, n_evlrs, count64 = struct.unpack_from("<QIQ", head, 235)
            count = count64 or count
        if not compressed and count * record_length > size - offset:
            raise _unreadable(
                path,
                f"its header gives {count} points of {record_length} bytes "
                f"({count * record_length} bytes) but {size - offset} bytes "
                f"follow the offset to point data {offset}",
            )
        projection: list[tuple[int, bytes]] = []
        fh.seek(header_size)
        pos = header_size
        for i in range(n_vlrs):
            vlr = fh.read(LAS_VLR_HEADER)
            record_id, length = struct.unpack_from("<HH", vlr, 18)
            pos += LAS_VLR_HEADER + length
            if pos > offset:
                raise _unreadable(
                    path, f"VLR {i + 1} of {n_vlrs} runs past the offset to point data {offset}"
                )
            if vlr[2:18].rstrip(b"\0") == PROJECTION_VLRS.encode():
                projection.append((record_id, fh.read(length)))
            else:
                fh.seek(pos)
        if n_evlrs:
            if not offset <= evlr_start <= size - n_evlrs * LAS_EVLR_HEADER:
                raise _unreadable(
                    path,
                    f"its header gives {n_evlrs} extended VLRs from byte "
                    f"{evlr_start}, beyond the file's {size} bytes",
                )
            pos = evlr_start
            for i in range(n_evlrs):
                fh.seek(pos)
                evlr = fh.read(LAS_EVLR_HEADER)
                (record_id,), (length,) = (
                    struct.unpack_from("<H", evlr, 18),
                    struct.unpack_from("<Q", evlr, 20),
                )
                pos += LAS_EVLR_HEADER + length
                if pos > size:
                    raise _unreadable(
                        path,
                        f"extended VLR {i + 1} of {n_evlrs} runs past the "
                        f"file's end ({size} bytes)",
                    )
                if evlr[2:18].rstrip(b"\0") == PROJECTION_VLRS.encode() and length < 1 << 20:
                    projection.append((record_id, fh.read(length)))
    return LasLayout((major, minor), count, record_length, compressed, tuple(projection))


def _read_las(path: Path) -> tuple[PointCloud, np.ndarray]:
    """Read LAS/LAZ with laspy, a million points at a time (a LAZ that claims more points
    than it holds fails in its first chunks, not in one allocation of all of them): scaled x,
    y, z (relative to the header's offset, which is returned with them) and RGB (16-bit
    scaled to 8-bit) if present. The header is checked first (:func:`las_layout`)."""
    laspy = _import_optional("laspy", "laspy", "LAS/LAZ")
    layout = las_layout(path)
    if layout.compressed and not laspy.LazBackend.detect_available():
        raise ImportError(
            f"reading LAZ file {path} needs a LAZ backend: pip install lazrs (or laszip)"
        )
    xyz: list[np.ndarray] = []
    rgb: list[np.ndarray] = []
    try:
        with laspy.open(str(path)) as reader:
            names = set(reader.header.point_format.dimension_names)
            colours = {"red", "green", "blue"} <= names
            scale = np.asarray(reader.header.scales, dtype=np.float64)
            origin = np.asarray(reader.header.offsets, dtype=np.float64)
            for chunk in reader.chunk_iterator(LAS_CHUNK):
                ints = np.column_stack(
                    [np.asarray(chunk.X), np.asarray(chunk.Y), np.asarray(chunk.Z)]
                )
                xyz.append(ints * scale)
                if colours:
                    rgb.append(
                        np.column_stack(
                            [np.asarray(chunk.red), np.asarray(chunk.green), np.asarray(chunk.blue)]
                        )
                    )
    except (laspy.errors.LaspyException, RuntimeError, ValueError, OSError) as err:
        reason = str(err).splitlines()[0] if str(err) else repr(err)
        raise _unreadable(path, f"{reason} (its header gives {layout.points} points)") from None
    points = np.concatenate(xyz) if xyz else np.empty((0, 3))
    if len(points) != layout.points:
        raise _unreadable(path, f"its header gives {layout.points} points, {len(points)} read")
    colors = _colors_to_uint8(np.concatenate(rgb)) if rgb else None
    return PointCloud(points, colors), origin


# EPSG units of length a GeoKeyDirectory gives, by code
EPSG_UNITS = {9001: "m", 9002: "ft", 9003: "us_ft"}
GEOKEY_DIRECTORY, WKT_CRS = 34735, 2112  # LASF_Projection record ids
LINEAR_GEOKEYS = {3076: "ProjLinearUnitsGeoKey", 4099: "VerticalUnitsGeoKey"}
_WKT_UNIT = re.compile(r'(\w*)UNIT\s*\[\s*"([^"]*)"\s*,\s*([-+0-9.eE]+)')


@dataclass(frozen=True)
class DeclaredUnit:
    """A unit of length a point-cloud file declares for its coordinates."""

    unit: str  # "m", "ft", "us_ft", or what the file says where it is none of them
    where: str  # which field says so, for a message


def declared_units(path: Path) -> list[DeclaredUnit]:
    """The units of length ``path`` declares: a LAS/LAZ file's GeoKeyDirectory VLR
    (ProjLinearUnitsGeoKey 3076, VerticalUnitsGeoKey 4099: EPSG 9001 metre, 9002 foot,
    9003 US survey foot) and WKT CRS (LAS 1.4: its UNIT / LENGTHUNIT entries of metres or
    feet). Other formats declare none (E57 is metres by its standard)."""
    path = Path(path)
    if path.suffix.lower() not in LAS_SUFFIXES:
        return []
    found = []
    for record_id, data in las_layout(path).projection:
        if record_id == GEOKEY_DIRECTORY and len(data) >= 8:
            shorts = struct.unpack(f"<{len(data) // 2}H", data[: len(data) // 2 * 2])
            for i in range(min(shorts[3], (len(shorts) - 4) // 4)):
                key, location, _, value = shorts[4 + 4 * i : 8 + 4 * i]
                if key in LINEAR_GEOKEYS and location == 0:
                    unit = EPSG_UNITS.get(value, f"EPSG unit {value}")
                    where = f"its GeoKey {LINEAR_GEOKEYS[key]} ({key}) = {value}"
                    found.append(DeclaredUnit(unit, where))
        elif record_id == WKT_CRS:
            wkt = data.split(b"\0", 1)[0].decode("latin-1")
            for kind, name, factor in _WKT_UNIT.findall(wkt):
                lower = name.lower()
                if kind.upper() in ("ANGLE", "SCALE", "TIME"):
                    continue
                if "foot" in lower or "feet" in lower:
                    us = "us" in lower or abs(float(factor) - 1200 / 3937) < 1e-9
                    found.append(DeclaredUnit("us_ft" if us else "ft", f'its WKT UNIT["{name}"]'))
                elif lower in ("metre", "meter", "m"):
                    found.append(DeclaredUnit("m", f'its WKT UNIT["{name}"]'))
    return found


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


def _read_e57(path: Path, keep_invalid: bool = False) -> PointCloud:
    """Read every scan of an E57 file with pye57, each moved by its pose, and concatenate them;
    points flagged invalid are left out, or with ``keep_invalid`` given as NaN rows. A file
    libe57 cannot read is an :class:`InputError` with libe57's reason."""
    pye57 = _import_optional("pye57", "pye57", "E57")
    from pye57 import libe57

    try:
        return _read_e57_scans(pye57, libe57, path, keep_invalid)
    except libe57.E57Exception as err:
        reason = next((line for line in str(err).splitlines() if line.strip()), repr(err))
        raise _unreadable(path, reason.strip()) from None


def _read_e57_scans(pye57: Any, libe57: Any, path: Path, keep_invalid: bool) -> PointCloud:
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
            rgb = None
            if with_colors:
                rgb = np.column_stack([data["colorRed"], data["colorGreen"], data["colorBlue"]])
            invalid = int(header.point_count) - len(xyz)  # pye57 left them out
            if keep_invalid and invalid > 0:
                xyz = np.vstack([xyz, np.full((invalid, 3), np.nan)])
                if rgb is not None:
                    rgb = np.vstack([rgb, np.zeros((invalid, 3), rgb.dtype)])
            all_points.append(xyz.astype(np.float64))
            all_colors.append(None if rgb is None else rgb.astype(np.uint8))
            log.debug("%s scan %d: %d points (%d invalid)", path, index, len(xyz), invalid)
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
        laspy = _import_optional("laspy", "laspy", "LAS/LAZ")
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

        pye57 = _import_optional("pye57", "pye57", "E57")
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
