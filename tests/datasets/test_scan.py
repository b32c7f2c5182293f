"""A dataset's scan as ingestion reads and checks it (descloc.datasets.scan): points that are
not finite dropped and counted, too few or all at one place refused, its units (the dataset's
`scan_units`, a LAS file's declared feet, an extent only millimetres give) and which of two
scans the `scanner:` key chooses."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from PIL import Image

from descloc.datasets import photos
from descloc.datasets.scan import MIN_SCAN_POINTS, read_scan
from descloc.errors import InputError
from descloc.pointcloud.formats import PointCloud, write_point_cloud


def _points(n: int = 2000, size: float = 10.0, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, size, (n, 3))


def _one_line(err: pytest.ExceptionInfo[BaseException], path: Path, *needles: str) -> None:
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{path}: "), text
    for needle in needles:
        assert needle in text, text


# --------------------------------------------------------------------------- points


def test_nan_rows_of_an_organised_pcd_are_dropped_and_counted(tmp_path: Path) -> None:
    """An organised PCD (WIDTH x HEIGHT, NaN where the laser saw nothing): its NaN rows are
    dropped and counted, not a refusal of the scan."""
    pts = _points(40 * 50)
    pts[::4] = np.nan  # 500 of 2000 rows without a return
    path = tmp_path / "scan.pcd"
    body = "\n".join(" ".join("nan" if np.isnan(v) else f"{v:.6f}" for v in p) for p in pts)
    path.write_text(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH 40\nHEIGHT 50\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2000\nDATA ascii\n{body}\n"
    )
    scan = read_scan(path)
    assert (scan.read, scan.dropped, len(scan.cloud)) == (2000, 500, 1500)
    assert np.isfinite(scan.points()).all()
    np.testing.assert_allclose(scan.points(), pts[np.isfinite(pts).all(axis=1)], atol=1e-5)


def test_invalid_points_of_an_e57_are_dropped_and_counted(tmp_path: Path) -> None:
    """An E57 whose scanner flagged 500 points invalid (cartesianInvalidState; 200 of them NaN,
    300 at the origin, as organised scans store them; libe57 cannot write NaN for a valid
    point): 500 dropped of 2000 read (before: dropped by pye57, uncounted)."""
    pye57 = pytest.importorskip("pye57")
    pts = _points()
    state = np.zeros(len(pts), np.int8)
    state[:500] = 2
    raw = pts.copy()
    raw[:200], raw[200:500] = np.nan, 0.0
    path = tmp_path / "scan.e57"
    e57 = pye57.E57(str(path), mode="w")
    e57.write_scan_raw(
        {
            "cartesianX": raw[:, 0],
            "cartesianY": raw[:, 1],
            "cartesianZ": raw[:, 2],
            "cartesianInvalidState": state,
        }  # fmt: skip
    )
    e57.close()
    scan = read_scan(path)
    assert (scan.read, scan.dropped, len(scan.cloud)) == (2000, 500, 1500)
    np.testing.assert_allclose(scan.points(), pts[500:], atol=1e-5)


def test_too_few_points_are_refused_naming_the_file_and_the_count(tmp_path: Path) -> None:
    path = tmp_path / "scan.ply"
    pts = _points(MIN_SCAN_POINTS + 50)
    pts[:100] = np.nan
    t = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts))
    assert o3d.t.io.write_point_cloud(str(path), t)
    with pytest.raises(InputError) as err:
        read_scan(path)
    _one_line(err, path, f"{MIN_SCAN_POINTS - 50} usable points", "100 not finite")


def test_points_all_at_one_place_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "scan.las"
    write_point_cloud(path, PointCloud(np.tile([[3.0, 4.0, 5.0]], (2000, 1))))
    with pytest.raises(InputError) as err:
        read_scan(path)
    _one_line(err, path, "2000 points", "one place", "(3, 4, 5)")


# --------------------------------------------------------------------------- units


def test_a_scan_in_millimetres_is_refused_without_scan_units(tmp_path: Path) -> None:
    path = tmp_path / "scan.ply"
    write_point_cloud(path, PointCloud(_points(size=12_000.0)))  # a 12 m room in mm
    with pytest.raises(InputError) as err:
        read_scan(path)
    _one_line(err, path, "probably in millimetres", "give scan_units")
    extent = int(str(err.value).split("its extent is ")[1].split()[0].replace(",", ""))
    assert 19_000 < extent < 21_000  # the 1-99 % box of 12,000 units a side: 20,366


@pytest.mark.parametrize(
    ("units", "scale"),
    [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0), ("ft", 0.3048), ("us_ft", 1200 / 3937)],
)
def test_scan_units_scale_the_scan_to_metres(tmp_path: Path, units: str, scale: float) -> None:
    pts = _points(size=12_000.0)
    path = tmp_path / "scan.las"
    write_point_cloud(path, PointCloud(pts))
    scan = read_scan(path, units=units)
    assert (scan.units, scan.scale) == (units, pytest.approx(scale, rel=1e-12))
    np.testing.assert_allclose(scan.points(), pts * scale, rtol=0, atol=1e-4 * scale)


def test_unknown_scan_units_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "scan.ply"
    write_point_cloud(path, PointCloud(_points()))
    with pytest.raises(InputError, match=r"scan\.ply: scan_units 'inch' .*m, cm, mm, ft, us_ft"):
        read_scan(path, units="inch")


def _las_with(path: Path, vlrs: list[tuple[int, bytes]], version: str = "1.2") -> Path:
    laspy = pytest.importorskip("laspy")
    header = laspy.LasHeader(point_format=6 if version == "1.4" else 2, version=version)
    for record_id, data in vlrs:
        header.vlrs.append(laspy.VLR("LASF_Projection", record_id, record_data=data))
    las = laspy.LasData(header)
    las.x, las.y, las.z = _points().T
    las.write(str(path))
    return path


def _geokeys(*keys: tuple[int, int]) -> bytes:
    """A GeoKeyDirectory (LAS VLR 34735): version 1.1.0, then (key, location 0, 1, value)."""
    shorts = [1, 1, 0, len(keys)]
    for key, value in keys:
        shorts += [key, 0, 1, value]
    return struct.pack(f"<{len(shorts)}H", *shorts)


WKT_US_FT = (
    'PROJCS["NAD83 / Vermont (ftUS)",GEOGCS["NAD83",DATUM["North_American_Datum_1983",'
    'SPHEROID["GRS 1980",6378137,298.257222101]],UNIT["degree",0.0174532925199433]],'
    'PROJECTION["Transverse_Mercator"],UNIT["US survey foot",0.304800609601219,'
    'AUTHORITY["EPSG","9003"]]]'
)
DECLARED = {
    "geokey_ft": ([(34735, _geokeys((1024, 1), (3076, 9002)))], "1.2", "ProjLinearUnitsGeoKey"),
    "geokey_vertical_us_ft": (
        [(34735, _geokeys((3076, 9001), (4099, 9003)))],
        "1.2",
        "VerticalUnitsGeoKey",
    ),  # fmt: skip
    "wkt_us_ft": ([(2112, WKT_US_FT.encode() + b"\0")], "1.4", "US survey foot"),
}


@pytest.mark.parametrize("case", sorted(DECLARED))
def test_a_las_declaring_feet_is_refused_without_scan_units(tmp_path: Path, case: str) -> None:
    vlrs, version, needle = DECLARED[case]
    path = _las_with(tmp_path / "scan.las", vlrs, version)
    with pytest.raises(InputError) as err:
        read_scan(path)
    _one_line(err, path, needle, "feet", "scan_units")
    scan = read_scan(path, units="us_ft")  # given, scan_units are trusted
    assert scan.units == "us_ft" and scan.points().max() < 10 * 0.305


def test_a_las_declaring_metres_is_read(tmp_path: Path) -> None:
    path = _las_with(tmp_path / "scan.las", [(34735, _geokeys((3076, 9001), (4099, 9001)))])
    scan = read_scan(path)
    assert (scan.units, scan.scale, len(scan.cloud)) == ("m", 1.0, 2000)


def test_scan_units_is_a_dataset_key_of_the_schema(repo: Path) -> None:
    import yaml

    from descloc.config import ConfigError, load_config

    shipped = yaml.safe_load((repo / "config" / "datasets.yaml").read_text())
    name = next(iter(shipped["datasets"]))
    shipped["datasets"][name]["scan_units"] = "mm"
    assert load_config(shipped, base_dir=repo).dataset(name)["scan_units"] == "mm"
    shipped["datasets"][name]["scan_units"] = "inch"
    with pytest.raises(ConfigError, match="scan_units"):
        load_config(shipped, base_dir=repo)


# --------------------------------------------------------------------------- ingestion


def _photos_dataset(root: Path) -> Path:
    for i in range(3):
        path = root / "photos" / f"{i}.jpg"
        path.parent.mkdir(parents=True, exist_ok=True)
        rgb = np.random.default_rng(i).integers(0, 255, (48, 64, 3), np.uint8)
        Image.fromarray(rgb).save(path, quality=90)
    return root


def _ingest(root: Path, out: Path, **options: object) -> dict:
    from fixtures.dataset_files import normalized_outputs
    from fixtures.options import split_config

    from descloc.steps import ingest

    opts = {"dataset": "mine", "format": "photos", "split": split_config("every_nth", step=3),
            "seed": 0, "scanner": None, "fov_deg": [10, 150], **options}  # fmt: skip
    ingest.main(opts, source=root, root=root, **normalized_outputs(out))
    return json.loads((out / "dataset.json").read_text())


def test_the_scanner_key_chooses_between_two_scans(tmp_path: Path) -> None:
    """scan.las and scan.e57 in a photos dataset: `scanner:` names the one to use, as
    find_scan's message says (before: find_scan refused even so, in the reader)."""
    root = _photos_dataset(tmp_path / "mine")
    write_point_cloud(root / "scan.las", PointCloud(_points(seed=1)))
    write_point_cloud(root / "scan.e57", PointCloud(_points(3000, seed=2)))
    with pytest.raises(
        InputError, match=r"more than one scan \(scan\.e57, scan\.las\).*`scanner:`"
    ):
        photos.read(root)
    assert photos.read(root, scanner="scan.e57").scanner == root / "scan.e57"
    from descloc.pointcloud.formats import read_point_cloud

    assert _ingest(root, tmp_path / "out", scanner="scan.e57")["files"]["scanner"]
    assert len(read_point_cloud(tmp_path / "out" / "scanner.ply")) == 3000


def test_scan_units_reach_the_ingested_scan(tmp_path: Path) -> None:
    """A scan in millimetres with the dataset's `scan_units: mm`: scanner.ply in metres."""
    from descloc.pointcloud.formats import read_point_cloud

    root = _photos_dataset(tmp_path / "mine")
    pts = _points(size=12_000.0)
    write_point_cloud(root / "scan.las", PointCloud(pts))
    with pytest.raises(InputError, match="probably in millimetres"):
        _ingest(root, tmp_path / "refused")
    _ingest(root, tmp_path / "out", scan_units="mm")
    back = read_point_cloud(tmp_path / "out" / "scanner.ply").points
    np.testing.assert_allclose(np.sort(back, axis=0), np.sort(pts / 1000, axis=0), atol=1e-6)


def test_a_las_scan_in_survey_coordinates_comes_to_the_local_frame_exactly(tmp_path: Path) -> None:
    """The same scene as a LAS file near the origin and at easting/northing 5e5/5.4e6 (the
    same integers, the header's offset moved by whole metres): moved to the local frame the
    points are bit for bit the same, since the large offset is never added to them as one
    float (before: x = X s + offset formed first, then less the frame offset: up to 5e-10 m
    apart, enough to flip float32 roundings and the registration's voxels downstream)."""
    from descloc.pointcloud.formats import PointCloud, write_point_cloud

    rng = np.random.default_rng(3)
    pts = rng.uniform(-40, 40, (5000, 3)) + [0.0, 0.0, 200.0]
    far = np.array([512_300.0, 5_401_200.0, 0.0])
    write_point_cloud(tmp_path / "near.las", PointCloud(pts))
    write_point_cloud(tmp_path / "far.las", PointCloud(pts), origin=far)
    near, survey = read_scan(tmp_path / "near.las"), read_scan(tmp_path / "far.las")
    np.testing.assert_allclose(survey.points() - far, pts, rtol=0, atol=1e-4)
    assert np.array_equal(survey.local(far), near.local(np.zeros(3)))
    assert not np.array_equal(survey.points() - far, near.points())  # the naive way is not
