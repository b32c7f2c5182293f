"""The survey scanners' point-cloud formats: LAS/LAZ (laspy; the header checked first with
:mod:`struct`, the units its CRS declares) and E57 (pye57)."""

from __future__ import annotations

import logging
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from descloc.pointcloud.cloud import (
    PointCloud,
    colors_to_uint8,
    import_optional,
    unreadable,
)

log = logging.getLogger(__name__)

LAS_SUFFIXES = (".las", ".laz")
E57_SUFFIXES = (".e57",)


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
    100-120 overwritten, say) is an :class:`InputError` naming the file and the value.

    Long: the header's fields checked in the file's order, each check with its own message
    naming the value.
    """
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(max(LAS_HEADER_SIZES.values()))
        if len(head) < LAS_HEADER_SIZES[0]:
            raise unreadable(path, f"the file is too short for a LAS header ({size} bytes)")
        if head[:4] != b"LASF":
            raise unreadable(path, f"no LAS signature (it starts with {head[:4]!r})")
        major, minor = head[24], head[25]
        if major != 1 or minor not in LAS_HEADER_SIZES:
            raise unreadable(path, f"unknown LAS version {major}.{minor}")
        header_size, offset, n_vlrs = struct.unpack_from("<HII", head, 94)
        format_id, record_length, count = struct.unpack_from("<BHI", head, 104)
        least = LAS_HEADER_SIZES[minor]
        if not least <= header_size <= size:
            raise unreadable(
                path,
                f"header size {header_size} (LAS {major}.{minor}: at least "
                f"{least}, within the file's {size} bytes)",
            )
        if not header_size <= offset <= size:
            raise unreadable(
                path,
                f"offset to point data {offset} lies outside the file ({header_size} to {size})",
            )
        room = offset - header_size
        if n_vlrs * LAS_VLR_HEADER > room:
            raise unreadable(
                path,
                f"its header gives {n_vlrs} VLRs, more than the {room} "
                "bytes between the header and the point data hold",
            )
        point_format, compressed = format_id & 0x3F, bool(format_id & 0x80)
        if point_format not in LAS_RECORD_SIZES:
            raise unreadable(path, f"unknown point format {point_format}")
        if record_length < LAS_RECORD_SIZES[point_format]:
            raise unreadable(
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
            raise unreadable(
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
                raise unreadable(
                    path, f"VLR {i + 1} of {n_vlrs} runs past the offset to point data {offset}"
                )
            if vlr[2:18].rstrip(b"\0") == PROJECTION_VLRS.encode():
                projection.append((record_id, fh.read(length)))
            else:
                fh.seek(pos)
        if n_evlrs:
            if not offset <= evlr_start <= size - n_evlrs * LAS_EVLR_HEADER:
                raise unreadable(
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
                    raise unreadable(
                        path,
                        f"extended VLR {i + 1} of {n_evlrs} runs past the "
                        f"file's end ({size} bytes)",
                    )
                if evlr[2:18].rstrip(b"\0") == PROJECTION_VLRS.encode() and length < 1 << 20:
                    projection.append((record_id, fh.read(length)))
    return LasLayout((major, minor), count, record_length, compressed, tuple(projection))


def read_las(path: Path) -> tuple[PointCloud, np.ndarray]:
    """Read LAS/LAZ with laspy, a million points at a time (a LAZ that claims more points
    than it holds fails in its first chunks, not in one allocation of all of them): scaled x,
    y, z (relative to the header's offset, which is returned with them) and RGB (16-bit
    scaled to 8-bit) if present. The header is checked first (:func:`las_layout`)."""
    laspy = import_optional("laspy", "laspy", "LAS/LAZ")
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
        raise unreadable(path, f"{reason} (its header gives {layout.points} points)") from None
    points = np.concatenate(xyz) if xyz else np.empty((0, 3))
    if len(points) != layout.points:
        raise unreadable(path, f"its header gives {layout.points} points, {len(points)} read")
    colors = colors_to_uint8(np.concatenate(rgb)) if rgb else None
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


def read_e57(path: Path, keep_invalid: bool = False) -> PointCloud:
    """Read every scan of an E57 file with pye57, each moved by its pose, and concatenate them;
    points flagged invalid are left out, or with ``keep_invalid`` given as NaN rows. A file
    libe57 cannot read is an :class:`InputError` with libe57's reason."""
    pye57 = import_optional("pye57", "pye57", "E57")
    from pye57 import libe57

    try:
        return _read_e57_scans(pye57, libe57, path, keep_invalid)
    except libe57.E57Exception as err:
        reason = next((line for line in str(err).splitlines() if line.strip()), repr(err))
        raise unreadable(path, reason.strip()) from None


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
