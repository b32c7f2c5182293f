"""Format photos (your photos and your scan) and the export that writes one from a normalised
dataset: the split from photos/queries/, intrinsics from cameras.csv or EXIF, the scan, and
the ground truth kept for evaluation only."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from descloc.data import Camera, DatasetRecords, ImageRecord
from descloc.datasets import photos
from descloc.datasets.export_photos import export_photos, focal_exif, insert_exif
from descloc.datasets.normalized import write_normalized
from descloc.errors import InputError, MissingInputError
from descloc.localization.intrinsics import exif_camera
from descloc.pointcloud.formats import PointCloud, read_point_cloud, write_point_cloud
from descloc.utils.geometry import Pose


def _jpeg(path, seed, size=(64, 48)):
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), np.uint8)).save(path, quality=90)
    return path


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    return PointCloud(rng.uniform(0, 5, (n, 3)), rng.integers(0, 255, (n, 3)).astype(np.uint8))


def test_exif_is_inserted_without_touching_the_pixels(tmp_path):
    src = _jpeg(tmp_path / "a.jpg", 0)
    out = tmp_path / "b.jpg"
    out.write_bytes(insert_exif(src.read_bytes(), focal_exif(52.5)))
    assert np.array_equal(np.asarray(Image.open(src)), np.asarray(Image.open(out)))
    cam = exif_camera(out).camera
    assert cam is not None and cam.params == pytest.approx((52.5, 32.0, 24.0), abs=1e-9)
    again = tmp_path / "c.jpg"  # a second insertion replaces the first, does not stack
    again.write_bytes(insert_exif(out.read_bytes(), focal_exif(30.05)))
    assert exif_camera(again).camera.params[0] == pytest.approx(30.05, abs=1e-6)
    assert again.read_bytes().count(b"Exif\x00\x00") == 1


@pytest.mark.parametrize("suffix", [".ply", ".las", ".e57"])
def test_reader_finds_split_intrinsics_scan_and_ground_truth(tmp_path, suffix):
    root = tmp_path / "mine"
    for i in range(4):
        path = _jpeg(root / "photos" / "walk" / f"{i}.jpg", i)
        path.write_bytes(insert_exif(path.read_bytes(), focal_exif(70.0 + i)))
    q = _jpeg(root / "photos" / "queries" / "q0.jpg", 9)
    q.write_bytes(insert_exif(q.read_bytes(), focal_exif(80.0)))
    cloud = _cloud()
    write_point_cloud(root / f"scan{suffix}", cloud)
    pose = Pose.from_quat_t([0.9, 0.1, -0.2, 0.3], [1.0, 2.0, 3.0])
    pd.DataFrame([{"image": "queries/q0.jpg", **pose.as_row()}]).to_csv(
        root / "ground_truth.csv", index=False
    )
    rec = photos.read(root)
    by_name = {r.name: r for r in rec.images}
    assert sorted(by_name) == ["queries/q0.jpg", "walk/0.jpg", "walk/1.jpg", "walk/2.jpg",
                               "walk/3.jpg"]  # fmt: skip
    assert [r.split for r in rec.images].count("query") == 1
    assert by_name["queries/q0.jpg"].split == "query" and by_name["walk/2.jpg"].split == "train"
    assert by_name["walk/2.jpg"].camera.params[0] == pytest.approx(72.0)
    assert by_name["queries/q0.jpg"].cam_from_world is not None
    assert by_name["walk/0.jpg"].cam_from_world is None
    assert rec.scanner == root / f"scan{suffix}" and rec.units == "m"
    # normalised, the scan becomes scanner.ply with the same points
    out = write_normalized(tmp_path / "norm", name="mine", fmt="photos", records=rec, link=True)
    back = read_point_cloud(out / "scanner.ply")
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-4)


def test_reader_refuses_what_it_cannot_use(tmp_path):
    root = tmp_path / "mine"
    root.mkdir()
    with pytest.raises(MissingInputError, match="no photos/ folder"):
        photos.read(root)
    _jpeg(root / "photos" / "a.jpg", 0)
    write_point_cloud(root / "scan.ply", _cloud())
    write_point_cloud(root / "scan.las", _cloud())
    with pytest.raises(InputError, match="more than one scan"):
        photos.read(root)
    (root / "scan.las").unlink()
    pd.DataFrame([{"image": "zz.jpg", "model": "SIMPLE_PINHOLE", "width": 64, "height": 48,
                   "params": "50 32 24"}]).to_csv(root / "cameras.csv", index=False)  # fmt: skip
    with pytest.raises(InputError, match="'zz.jpg' is not in"):
        photos.read(root)


def test_photos_without_exif_have_no_intrinsics(tmp_path, caplog):
    root = tmp_path / "mine"
    a = _jpeg(root / "photos" / "a.jpg", 0)
    a.write_bytes(insert_exif(a.read_bytes(), focal_exif(60.0)))
    _jpeg(root / "photos" / "b.jpg", 1)  # no EXIF: all or nothing
    rec = photos.read(root)
    assert all(r.camera is None for r in rec.images) and rec.scanner is None
    assert "b.jpg" in caplog.text


def test_export_writes_a_photos_dataset_the_reader_reads_back(tmp_path):
    images, cams = [], {}
    for i, split in enumerate(["train", "train", "query"]):
        name = f"{split}/{i:04d}.jpg"
        src = _jpeg(tmp_path / "src" / name, i)
        cam = Camera(model="PINHOLE", width=64, height=48, params=(50.0, 50.0, 32.0, 24.0))
        pose = Pose.from_quat_t([1.0, 0.0, 0.1 * i, 0.0], [0.0, float(i), 2.0])
        images.append(ImageRecord(name=name, source=src, split=split, camera=cam,
                                  cam_from_world=pose))  # fmt: skip
        cams[name] = cam
    write_point_cloud(tmp_path / "scanner.ply", _cloud(1000))
    records = DatasetRecords(images=images, units="m", scanner=tmp_path / "scanner.ply")
    norm = write_normalized(tmp_path / "norm", name="s", fmt="synthetic", records=records,
                            link=False)  # fmt: skip
    out = export_photos(norm, tmp_path / "exported", scan_suffix=".e57", crop_half=True)
    assert not (out / "cameras.csv").exists()  # every camera fits EXIF
    rec = photos.read(out)
    by_name = {r.name: r for r in rec.images}
    assert set(by_name) == {"train/0000.jpg", "train/0001.jpg", "queries/query/0002.jpg"}
    assert by_name["queries/query/0002.jpg"].split == "query"
    assert by_name["train/0001.jpg"].camera.params == pytest.approx((50.0, 32.0, 24.0))
    assert np.array_equal(
        np.asarray(Image.open(out / "photos" / "queries/query/0002.jpg")),
        np.asarray(Image.open(norm / "images" / "query/0002.jpg")),
    )
    want = images[2].cam_from_world
    got = by_name["queries/query/0002.jpg"].cam_from_world
    np.testing.assert_allclose(got.R, want.R, atol=1e-9)
    np.testing.assert_allclose(got.t, want.t, atol=1e-9)
    scan = read_point_cloud(out / "scan.e57").points
    full = read_point_cloud(norm / "scanner.ply").points
    assert len(scan) == pytest.approx(len(full) / 2, abs=2)
    assert scan[:, 0].max() < np.median(full[:, 0])


def test_cameras_that_cannot_be_are_refused_naming_the_photo(tmp_path):
    from descloc.localization.intrinsics import FovBounds

    root = tmp_path / "mine"
    _jpeg(root / "photos" / "a.jpg", 0)  # 64x48
    rows = [{"image": "a.jpg", "model": "SIMPLE_PINHOLE", "width": 640, "height": 480,
             "params": "500 320 240"}]  # fmt: skip
    pd.DataFrame(rows).to_csv(root / "cameras.csv", index=False)
    with pytest.raises(InputError, match=r"a\.jpg: the camera is 640x480, the photo 64x48"):
        photos.read(root)
    rows[0].update(width=64, height=48, params="50 320 240")  # the principal point outside
    pd.DataFrame(rows).to_csv(root / "cameras.csv", index=False)
    with pytest.raises(InputError, match=r"a\.jpg: .*principal point \(320, 240\) is outside"):
        photos.read(root)
    rows[0].update(params="50 32 24")  # 65 degrees: within the default bounds, not these
    pd.DataFrame(rows).to_csv(root / "cameras.csv", index=False)
    assert photos.read(root).images[0].camera.params == (50.0, 32.0, 24.0)
    with pytest.raises(InputError, match=r"a\.jpg: .*field of view 65.2 deg"):
        photos.read(root, fov_bounds=FovBounds(10.0, 60.0))
    (root / "cameras.csv").unlink()
    b = _jpeg(root / "photos" / "b.jpg", 1)  # an EXIF focal length of 0.9 px: 176 degrees
    b.write_bytes(insert_exif(b.read_bytes(), focal_exif(0.9)))
    with pytest.raises(InputError, match=r"b\.jpg: .*focal length 0.9 px gives a field of view"):
        photos.read(root)


def test_the_ingest_step_gives_the_configured_bounds_to_the_reader(tmp_path):
    from fixtures.dataset_files import normalized_outputs
    from fixtures.options import split_config

    from descloc.steps import ingest

    root = tmp_path / "mine"
    for i in range(3):
        _jpeg(root / "photos" / f"{i}.jpg", i)
    pd.DataFrame([{"image": f"{i}.jpg", "model": "SIMPLE_PINHOLE", "width": 64, "height": 48,
                   "params": "50 32 24"} for i in range(3)]).to_csv(root / "cameras.csv",
                                                                    index=False)  # fmt: skip
    options = {"dataset": "mine", "format": "photos", "split": split_config("every_nth", step=3),
               "seed": 0, "scanner": None, "fov_deg": [10, 60]}  # fmt: skip
    with pytest.raises(InputError, match=r"0\.jpg: .*field of view 65.2 deg .* outside 10-60"):
        ingest.main(options, source=root, root=root, **normalized_outputs(tmp_path / "out"))


@pytest.mark.parametrize("suffix", [".las", ".e57", ".ply", ".pcd"])
def test_a_scan_in_survey_coordinates_is_kept_to_the_millimetre(tmp_path, suffix):
    """A scan at easting 512,000 m / northing 5,401,000 m (1 mm grid) and its ground truth:
    ingested in a local frame whose offset, recorded in dataset.json, gives every scan point
    back to 1 mm and the ground-truth centres exactly (before: scanner.ply in float32, which
    resolves 0.5 m there, and no offset)."""
    import json

    import open3d as o3d

    root = tmp_path / "site"
    for i in range(3):
        _jpeg(root / "photos" / f"{i}.jpg", i)
    _jpeg(root / "photos" / "queries" / "q.jpg", 7)
    east = np.array([512_345.0, 5_401_234.0, 312.0])
    rng = np.random.default_rng(1)
    pts = np.round(rng.uniform(-20, 20, (3000, 3)) + east, 3)
    if suffix == ".pcd":  # as a PCD of doubles comes: open3d's writer, float64 tensors
        t = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts, dtype=o3d.core.float64))
        o3d.t.io.write_point_cloud(str(root / "scan.pcd"), t)
    elif suffix == ".ply":
        t = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts, dtype=o3d.core.float64))
        o3d.t.io.write_point_cloud(str(root / "scan.ply"), t)
    else:
        write_point_cloud(root / f"scan{suffix}", PointCloud(pts))
    centre = east + [3.0, -4.0, 1.5]
    pose = Pose.from_center(Pose.from_quat_t([0.9, 0.1, -0.2, 0.3], [0, 0, 0]).R, centre)
    pd.DataFrame([{"image": "queries/q.jpg", **pose.as_row()}]).to_csv(
        root / "ground_truth.csv", index=False, float_format="%.17g"
    )
    out = write_normalized(tmp_path / "norm", name="site", fmt="photos",
                           records=photos.read(root), link=True)  # fmt: skip
    offset = np.array(json.loads((out / "dataset.json").read_text())["frame_offset"])
    assert offset.tolist() == [512_300.0, 5_401_200.0, 0.0]
    back = read_point_cloud(out / "scanner.ply").points
    assert np.abs(back[:, :2]).max() < 100  # local: a float32 resolves 4 um there
    order = np.lexsort(pts.T)
    got = back[np.lexsort((back + offset).T)] + offset
    np.testing.assert_allclose(got, pts[order], rtol=0, atol=1e-3)
    from descloc.data import read_gt_poses

    gt = read_gt_poses(out / "gt_poses.csv")["queries/q.jpg"]
    np.testing.assert_allclose(gt.center + offset, centre, rtol=0, atol=1e-6)
