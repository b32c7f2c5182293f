"""Point-cloud readers and the PLY writer (PLY, PCD, LAS/LAZ, E57), and PointCloud itself."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from fixtures.point_clouds import random_cloud

from descloc.errors import InputError
from descloc.pointcloud.formats import PointCloud, read_point_cloud, write_ply, write_point_cloud

# --------------------------------------------------------------------------- PointCloud


def test_pointcloud_coerces_and_validates() -> None:
    cloud = PointCloud(np.arange(6, dtype=np.int32).reshape(2, 3), np.array([[1, 2, 3]] * 2))
    assert cloud.points.dtype == np.float64 and cloud.colors is not None
    assert cloud.colors.dtype == np.uint8 and len(cloud) == 2
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        PointCloud(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="colors must have shape"):
        PointCloud(np.zeros((4, 3)), np.zeros((3, 3), np.uint8))
    with pytest.raises(ValueError, match="0..255"):
        PointCloud(np.zeros((1, 3)), np.array([[0, 256, 0]]))
    with pytest.raises(TypeError, match="uint8"):
        PointCloud(np.zeros((1, 3)), np.array([[0.5, 0.5, 0.5]]))


def test_subset_mask_and_index() -> None:
    cloud = random_cloud(10)
    mask = np.zeros(10, bool)
    mask[[2, 5]] = True
    by_mask = cloud.subset(mask)
    by_index = cloud.subset([5, 2])
    np.testing.assert_array_equal(by_mask.points, cloud.points[[2, 5]])
    np.testing.assert_array_equal(by_index.points, cloud.points[[5, 2]])
    assert by_index.colors is not None and cloud.colors is not None
    np.testing.assert_array_equal(by_index.colors, cloud.colors[[5, 2]])
    assert len(cloud.subset([])) == 0
    assert cloud.subset(np.array([1])).points.shape == (1, 3)
    with pytest.raises(ValueError, match="mask"):
        cloud.subset(np.ones(3, bool))
    uncoloured = random_cloud(4, colors=False).subset([0, 1])
    assert uncoloured.colors is None


# --------------------------------------------------------------------------- PLY


def test_ply_round_trip_with_colours(tmp_path: Path) -> None:
    cloud = random_cloud(200)
    out = write_ply(tmp_path / "sub" / "map.ply", cloud)
    assert out == tmp_path / "sub" / "map.ply"
    assert [p.name for p in out.parent.iterdir()] == ["map.ply"]  # no temporary left behind
    raw = out.read_bytes()
    header = raw[: raw.index(b"end_header\n") + len(b"end_header\n")].decode("ascii")
    assert "format binary_little_endian 1.0" in header
    assert "element vertex 200" in header
    assert "property float x" in header and "property uchar red" in header
    assert len(raw) - len(header) == 200 * (3 * 4 + 3)
    back = read_point_cloud(out)
    assert back.points.dtype == np.float64 and back.colors is not None
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-6)
    np.testing.assert_array_equal(back.colors, cloud.colors)


def test_ply_round_trip_without_colours_and_open3d_reads_it(tmp_path: Path) -> None:
    cloud = random_cloud(30, colors=False)
    out = write_ply(tmp_path / "plain.ply", cloud)
    back = read_point_cloud(out)
    assert back.colors is None
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-6)
    legacy = o3d.io.read_point_cloud(str(out))
    np.testing.assert_allclose(np.asarray(legacy.points), cloud.points, atol=1e-6)


def test_write_ply_warns_about_float32_precision(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    cloud = PointCloud(np.array([[500000.123, 4000000.456, 10.0], [1.0, 2.0, 3.0]]))
    with caplog.at_level(logging.WARNING, logger="descloc.pointcloud.formats"):
        write_ply(tmp_path / "utm.ply", cloud)
    assert "float32" in caplog.text


def test_write_ply_rejects_empty_and_keeps_old_file_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "map.ply"
    target.write_bytes(b"old")
    with pytest.raises(ValueError, match="empty"):
        write_ply(target, PointCloud(np.empty((0, 3))))
    assert target.read_bytes() == b"old"


# --------------------------------------------------------------------------- PCD


def test_pcd_round_trip_with_colours(tmp_path: Path) -> None:
    cloud = random_cloud(100)
    assert cloud.colors is not None
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    pcd.colors = o3d.utility.Vector3dVector(cloud.colors / 255.0)
    path = tmp_path / "map.pcd"
    assert o3d.io.write_point_cloud(str(path), pcd)
    back = read_point_cloud(path)
    assert back.colors is not None and back.colors.dtype == np.uint8
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-5)
    np.testing.assert_array_equal(back.colors, cloud.colors)


def test_pcd_intensity_only_gives_grey(tmp_path: Path) -> None:
    points = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    intensity = np.array([[0.0], [0.5], [1.0], [0.25]], dtype=np.float32)
    pcd = o3d.t.geometry.PointCloud()
    pcd.point.positions = o3d.core.Tensor(points)
    pcd.point.intensity = o3d.core.Tensor(intensity)
    path = tmp_path / "scan.pcd"
    assert o3d.t.io.write_point_cloud(str(path), pcd)
    back = read_point_cloud(path)
    assert back.colors is not None
    np.testing.assert_array_equal(back.colors[:, 0], [0, 128, 255, 64])
    np.testing.assert_array_equal(back.colors[:, 0], back.colors[:, 1])
    np.testing.assert_array_equal(back.colors[:, 0], back.colors[:, 2])


def test_pcd_integer_intensity_0_255_kept(tmp_path: Path) -> None:
    pcd = o3d.t.geometry.PointCloud()
    pcd.point.positions = o3d.core.Tensor(np.eye(3))
    pcd.point.intensity = o3d.core.Tensor(np.array([[10.0], [200.0], [255.0]], np.float32))
    path = tmp_path / "scan.pcd"
    assert o3d.t.io.write_point_cloud(str(path), pcd)
    back = read_point_cloud(path)
    assert back.colors is not None
    np.testing.assert_array_equal(back.colors[:, 1], [10, 200, 255])


# --------------------------------------------------------------------------- LAS / LAZ


def _write_las(path: Path) -> tuple[np.ndarray, np.ndarray]:
    laspy = pytest.importorskip("laspy")
    header = laspy.LasHeader(point_format=2, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.01])
    header.offsets = np.array([500000.0, 4000000.0, 100.0])
    las = laspy.LasData(header)
    xyz = np.array(
        [
            [500000.123, 4000000.001, 100.5],
            [500001.5, 4000002.0, 101.25],
            [499999.999, 3999999.5, 99.0],
        ]
    )
    las.x, las.y, las.z = xyz.T
    rgb16 = np.array([[65535, 0, 32896], [256, 512, 1000], [0, 65535, 257]], dtype=np.uint16)
    las.red, las.green, las.blue = rgb16.T
    las.write(str(path))
    # the raw integers really use the offset and scale
    raw = laspy.read(str(path))
    np.testing.assert_array_equal(np.asarray(raw.X), [123, 1500, -1])
    return xyz, rgb16


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_las_round_trip_scaled_xyz_and_16bit_colour(tmp_path: Path, suffix: str) -> None:
    if suffix == ".laz":
        pytest.importorskip("lazrs")
    path = tmp_path / f"map{suffix}"
    xyz, rgb16 = _write_las(path)
    back = read_point_cloud(path)
    np.testing.assert_allclose(back.points, xyz, atol=1e-9)
    assert back.colors is not None
    np.testing.assert_array_equal(back.colors, np.rint(rgb16 / 257.0).astype(np.uint8))
    np.testing.assert_array_equal(back.colors[0], [255, 0, 128])


def test_las_8bit_colours_in_16bit_fields_kept(tmp_path: Path) -> None:
    laspy = pytest.importorskip("laspy")
    las = laspy.LasData(laspy.LasHeader(point_format=3, version="1.2"))
    las.x, las.y, las.z = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    las.red, las.green, las.blue = np.array([[10, 255], [0, 1], [128, 7]], dtype=np.uint16)
    path = tmp_path / "eight.las"
    las.write(str(path))
    back = read_point_cloud(path)
    assert back.colors is not None
    np.testing.assert_array_equal(back.colors, [[10, 0, 128], [255, 1, 7]])


def test_las_without_colour(tmp_path: Path) -> None:
    laspy = pytest.importorskip("laspy")
    las = laspy.LasData(laspy.LasHeader(point_format=1, version="1.2"))
    las.x, las.y, las.z = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]])
    path = tmp_path / "plain.las"
    las.write(str(path))
    back = read_point_cloud(path)
    assert back.colors is None
    np.testing.assert_allclose(back.points, [[0, 2, 4], [1, 3, 5]], atol=1e-3)


def test_missing_laspy_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "map.las"
    path.write_bytes(b"LASF")
    monkeypatch.setitem(sys.modules, "laspy", None)
    with pytest.raises(ImportError, match="laspy"):
        read_point_cloud(path)


def test_missing_pye57_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "map.e57"
    path.write_bytes(b"ASTM-E57")
    monkeypatch.setitem(sys.modules, "pye57", None)
    with pytest.raises(ImportError, match="pye57"):
        read_point_cloud(path)


# --------------------------------------------------------------------------- E57


def test_e57_scans_concatenated_with_poses_applied(tmp_path: Path) -> None:
    pye57 = pytest.importorskip("pye57")
    path = tmp_path / "scan.e57"
    local_a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]])
    local_b = np.array([[1.0, 0, 0], [0, 1, 0], [2, 3, 4]])
    rgb_a = np.array([[0, 0, 0], [255, 255, 255], [1, 2, 3], [200, 100, 50]], dtype=np.uint8)
    rgb_b = np.array([[9, 8, 7], [6, 5, 4], [3, 2, 1]], dtype=np.uint8)
    translation = np.array([10.0, 20.0, 30.0])
    half = np.sqrt(0.5)  # 90 degrees about z: (x, y, z) -> (-y, x, z)
    e57 = pye57.E57(str(path), mode="w")
    for local, rgb, rotation, shift in [
        (local_a, rgb_a, np.array([1.0, 0, 0, 0]), translation),
        (local_b, rgb_b, np.array([half, 0, 0, half]), np.array([-1.0, 0, 0])),
    ]:
        data = {
            "cartesianX": local[:, 0],
            "cartesianY": local[:, 1],
            "cartesianZ": local[:, 2],
            "colorRed": rgb[:, 0],
            "colorGreen": rgb[:, 1],
            "colorBlue": rgb[:, 2],
        }
        e57.write_scan_raw(data, rotation=rotation, translation=shift)
    e57.close()
    back = read_point_cloud(path)
    rotated_b = np.column_stack([-local_b[:, 1], local_b[:, 0], local_b[:, 2]])
    expected = np.vstack([local_a + translation, rotated_b + [-1.0, 0, 0]])
    np.testing.assert_allclose(back.points, expected, atol=1e-5)
    assert back.colors is not None
    np.testing.assert_array_equal(back.colors, np.vstack([rgb_a, rgb_b]))


def test_e57_without_colour(tmp_path: Path) -> None:
    pye57 = pytest.importorskip("pye57")
    path = tmp_path / "plain.e57"
    local = np.array([[0.0, 0, 0], [1, 2, 3]])
    e57 = pye57.E57(str(path), mode="w")
    e57.write_scan_raw(
        {"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2]},
        translation=np.array([0.0, 0.0, 5.0]),
    )
    e57.close()
    back = read_point_cloud(path)
    assert back.colors is None
    np.testing.assert_allclose(back.points, local + [0, 0, 5], atol=1e-5)


def test_e57_invalid_points_dropped(tmp_path: Path) -> None:
    pye57 = pytest.importorskip("pye57")
    path = tmp_path / "invalid.e57"
    local = np.array([[0.0, 0, 0], [1, 2, 3], [4, 5, 6]])
    e57 = pye57.E57(str(path), mode="w")
    e57.write_scan_raw(
        {
            "cartesianX": local[:, 0],
            "cartesianY": local[:, 1],
            "cartesianZ": local[:, 2],
            "cartesianInvalidState": np.array([0, 2, 0], dtype=np.int8),
        }
    )
    e57.close()
    back = read_point_cloud(path)
    np.testing.assert_allclose(back.points, local[[0, 2]], atol=1e-5)


# --------------------------------------------------------------------------- read errors


def test_unknown_extension_names_file(tmp_path: Path) -> None:
    path = tmp_path / "cloud.xyz"
    path.write_text("0 0 0\n")
    with pytest.raises(ValueError, match=r"cloud\.xyz"):
        read_point_cloud(path)


def test_missing_file_names_file(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.ply"
    with pytest.raises(FileNotFoundError, match=r"nowhere\.ply"):
        read_point_cloud(path)


@pytest.mark.parametrize("suffix", [".ply", ".pcd"])
def test_empty_cloud_names_file(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    if suffix == ".ply":
        path.write_bytes(
            b"ply\nformat binary_little_endian 1.0\nelement vertex 0\n"
            b"property float x\nproperty float y\nproperty float z\nend_header\n"
        )
    else:
        path.write_text(
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
            "WIDTH 0\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 0\nDATA ascii\n"
        )
    with pytest.raises(ValueError, match=rf"empty{suffix}"):
        read_point_cloud(path)


def test_empty_las_names_file(tmp_path: Path) -> None:
    laspy = pytest.importorskip("laspy")
    las = laspy.LasData(laspy.LasHeader(point_format=2, version="1.2"))
    path = tmp_path / "empty.las"
    las.write(str(path))
    with pytest.raises(ValueError, match=r"empty\.las"):
        read_point_cloud(path)


# --------------------------------------------------------------------------- unreadable files
# Every unreadable file is one InputError line naming it: no library's multi-line text, no
# struct.error, no 16 GB allocation from a corrupted LAS header, no garbage points.


def _one_line(err: pytest.ExceptionInfo[BaseException], path: Path, *needles: str) -> None:
    text = str(err.value)
    assert isinstance(err.value, InputError), repr(err.value)
    assert "\n" not in text and text.startswith(f"{path}: "), text
    for needle in needles:
        assert needle in text, text


def _las_bytes(n: int = 2000) -> bytes:
    import io

    laspy = pytest.importorskip("laspy")
    las = laspy.LasData(laspy.LasHeader(point_format=2, version="1.2"))
    las.x, las.y, las.z = np.random.default_rng(0).uniform(0, 10, (3, n))
    buf = io.BytesIO()
    las.write(buf)
    return buf.getvalue()


def _patch(data: bytes, at: int, fmt: str, value: int) -> bytes:
    import struct

    out = bytearray(data)
    struct.pack_into(fmt, out, at, value)
    return bytes(out)


def _ff(data: bytes) -> bytes:
    return data[:100] + b"\xff" * 20 + data[120:]


LAS_CASES = {
    # bytes 100-120 of the header 0xff (VLR count, point format, record length, point count):
    # laspy looped over 4 billion VLRs, allocating 16+ GB for minutes
    "header_ff": (_ff, "4294967295 VLRs"),
    "vlr_count": (lambda d: _patch(d, 100, "<I", 70_000_000), "70000000 VLRs"),
    "point_count": (lambda d: _patch(d, 107, "<I", 1_000_000_000), "1000000000 points"),
    "point_offset": (lambda d: _patch(d, 96, "<I", 10**7), "offset to point data 10000000"),
    "header_size": (lambda d: _patch(d, 94, "<H", 100), "header size 100"),
    "record_length": (lambda d: _patch(d, 105, "<H", 3), "record length 3"),
    "truncated": (lambda d: d[: len(d) // 2], "2000 points"),
    "too_short": (lambda d: d[:50], "too short"),
    "signature": (lambda d: b"XXXX" + d[4:], "signature"),
}


@pytest.mark.parametrize("case", sorted(LAS_CASES))
def test_a_bad_las_header_is_one_line_naming_the_file(tmp_path: Path, case: str) -> None:
    corrupt, needle = LAS_CASES[case]
    path = tmp_path / "scan.las"
    path.write_bytes(corrupt(_las_bytes()))
    with pytest.raises(InputError) as err:
        read_point_cloud(path)
    _one_line(err, path, needle)


def test_a_laz_claiming_more_points_than_it_holds_is_refused(tmp_path: Path) -> None:
    pytest.importorskip("lazrs")
    laspy = pytest.importorskip("laspy")
    (tmp_path / "ok.las").write_bytes(_las_bytes())
    las = laspy.read(tmp_path / "ok.las")
    las.write(str(tmp_path / "ok.laz"))
    data = (tmp_path / "ok.laz").read_bytes()
    path = tmp_path / "scan.laz"
    path.write_bytes(_patch(data, 107, "<I", 4_000_000_000))  # 104 GB of records if believed
    with pytest.raises(InputError) as err:
        read_point_cloud(path)
    _one_line(err, path, "cannot read")


PLY_HEAD = b"ply\nformat binary_little_endian 1.0\nelement vertex 100\n"
PLY_XYZ = b"property float x\nproperty float y\nproperty float z\n"
PCD_HEAD = (
    b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
    b"WIDTH 100\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 100\n"
)
BAD_FILES = {
    "garbage.ply": (np.random.default_rng(0).bytes(5000), "not a PLY file"),
    # open3d gave 100 points of uninitialised memory for this one
    "header_only.ply": (PLY_HEAD + PLY_XYZ + b"end_header\n", "100 vertices"),
    "truncated.ply": (PLY_HEAD + PLY_XYZ + b"end_header\n" + bytes(600), "100 vertices"),
    "no_end.ply": (PLY_HEAD + PLY_XYZ, "end_header"),
    "no_xyz.ply": (PLY_HEAD + b"property float a\nend_header\n" + bytes(400), "x, y, z"),
    "short_ascii.ply": (
        PLY_HEAD.replace(b"binary_little_endian", b"ascii") + PLY_XYZ + b"end_header\n1 2 3\n",
        "100 vertices",
    ),
    "garbage.pcd": (np.random.default_rng(1).bytes(5000), "not a PCD file"),
    "header_only.pcd": (PCD_HEAD + b"DATA binary\n", "100 points"),
    "truncated.pcd": (PCD_HEAD + b"DATA binary\n" + bytes(600), "100 points"),
    "short_ascii.pcd": (PCD_HEAD + b"DATA ascii\n1 2 3\n", "100 points"),
    "no_xyz.pcd": (PCD_HEAD.replace(b"x y z", b"a b c") + b"DATA binary\n" + bytes(1200), "x"),
    "garbage.e57": (np.random.default_rng(2).bytes(5000), "checksum"),
    "empty.ply": (b"", "empty"),
    "empty.pcd": (b"", "empty"),
    "empty.las": (b"", "empty"),
    "empty.laz": (b"", "empty"),
    "empty.e57": (b"", "empty"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_an_unreadable_file_is_one_line_naming_the_file(tmp_path: Path, name: str) -> None:
    data, needle = BAD_FILES[name]
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(InputError) as err:
        read_point_cloud(path)
    _one_line(err, path, needle)


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".las", ".e57"])
def test_a_file_without_points_is_an_input_error(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"none{suffix}"
    if suffix == ".ply":
        path.write_bytes(PLY_HEAD.replace(b"100", b"0") + PLY_XYZ + b"end_header\n")
    elif suffix == ".pcd":
        path.write_bytes(PCD_HEAD.replace(b"100", b"0") + b"DATA ascii\n")
    elif suffix == ".las":
        path.write_bytes(_las_bytes(0))
    else:
        pye57 = pytest.importorskip("pye57")
        pye57.E57(str(path), mode="w").close()  # an E57 with no scan
    with pytest.raises(InputError) as err:
        read_point_cloud(path)
    _one_line(err, path, "no points")


# --------------------------------------------------------------------------- precision


@pytest.mark.parametrize("suffix", [".e57", ".las", ".ply", ".pcd"])
def test_survey_coordinates_round_trip_to_the_millimetre(tmp_path: Path, suffix: str) -> None:
    """Easting 512,000 m / northing 5,401,000 m on a 1 mm grid: write_point_cloud's E57
    (before: single-precision coordinates, 0.25 m off) and LAS (0.1 mm scale), and PLY / PCD
    of doubles as open3d writes them, come back within 1 mm."""
    rng = np.random.default_rng(3)
    pts = np.round(rng.uniform(-30, 30, (2000, 3)) + [512_000.0, 5_401_000.0, 250.0], 3)
    path = tmp_path / f"survey{suffix}"
    if suffix in (".ply", ".pcd"):
        t = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts, dtype=o3d.core.float64))
        assert o3d.t.io.write_point_cloud(str(path), t)
    else:
        write_point_cloud(path, PointCloud(pts))
    back = read_point_cloud(path).points
    assert back.shape == pts.shape
    np.testing.assert_allclose(back, pts, rtol=0, atol=1e-3)
