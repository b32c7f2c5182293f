"""Round trips of every dataset reader on tiny files written in each exact format."""

from __future__ import annotations

import json
import logging
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.format_fixtures import (
    BundlerCamera,
    look_at,
    ring_poses,
    write_7scenes,
    write_bundler,
    write_cambridge,
    write_colmap,
    write_image,
    write_middlebury,
    write_strecha,
    write_synthetic,
)

from descloc.data import Camera
from descloc.datasets import (
    FORMATS,
    bundler,
    cambridge,
    colmap_model,
    folder,
    get_reader,
    middlebury,
    sevenscenes,
)
from descloc.datasets import strecha as strecha_mod
from descloc.datasets import synthetic_scene as synthetic_mod
from descloc.errors import InputError
from descloc.utils.geometry import Pose

ATOL = 1e-9


def assert_same_pose(got: Pose | None, want: Pose, atol: float = ATOL) -> None:
    assert got is not None
    np.testing.assert_allclose(got.center, want.center, atol=atol)
    np.testing.assert_allclose(got.viewing_direction, want.viewing_direction, atol=atol)
    np.testing.assert_allclose(got.R, want.R, atol=atol)
    np.testing.assert_allclose(got.t, want.t, atol=atol * max(1.0, np.abs(want.t).max()))


def by_name(records):
    return {r.name: r for r in records.images}


def replace_line(path: Path, lineno: int, text: str) -> None:
    lines = path.read_text().splitlines()
    lines[lineno - 1] = text
    path.write_text("\n".join(lines) + "\n")


def replace_field(path: Path, lineno: int, index: int, text: str, sep: str | None = None) -> None:
    """Replace field ``index`` of line ``lineno`` (1-based; fields split on ``sep``)."""
    lines = path.read_text().splitlines()
    fields = lines[lineno - 1].split(sep)
    fields[index] = text
    lines[lineno - 1] = (sep or " ").join(fields)
    path.write_text("\n".join(lines) + "\n")


# every spelling of a non-finite number that Python's float() accepts is refused
NON_FINITE = ("nan", "inf", "-Infinity")


def non_finite(where: object, what: str) -> str:
    """The pattern of the error for a non-finite ``what``: the message starts with ``where``
    (``FILE:LINE``, or a model folder and image) and names the quantity."""
    return "^" + re.escape(f"{where}: ") + ".*" + re.escape(what) + ".*not finite"


def test_every_format_has_a_reader():
    for fmt, module in FORMATS.items():
        if module == "synthetic":
            continue
        assert callable(get_reader(fmt))


# --- Cambridge ------------------------------------------------------------------------------


def _cambridge_views():
    poses = ring_poses(5, radius=20.0, height=2.0)
    train = {f"seq1/frame{k + 1:05d}.png": poses[k] for k in range(3)}
    test = {f"seq2/frame{k + 1:05d}.png": poses[3 + k] for k in range(2)}
    return train, test


def test_cambridge_round_trip(tmp_path, caplog):
    train, test = _cambridge_views()
    focals = {name: 40.0 + k for k, name in enumerate([*train, *test])}
    write_cambridge(tmp_path, train, test, focals=focals, absurd_train=2, absurd_test=1)
    with caplog.at_level(logging.WARNING):
        recs = cambridge.read(tmp_path)
    assert "skipped 2 rows" in caplog.text and "skipped 1 rows" in caplog.text
    assert recs.units == "m"
    got = by_name(recs)
    assert sorted(got) == sorted([*train, *test])  # absurd rows are gone
    for name, pose in {**train, **test}.items():
        r = got[name]
        assert r.split == ("train" if name in train else "query")
        assert r.source == tmp_path / name
        assert_same_pose(r.cam_from_world, pose, atol=1e-9)
        # NVM names end in .jpg, the files in .png: matched by stem
        assert r.camera == Camera(
            model="SIMPLE_PINHOLE", width=64, height=36, params=(focals[name], 32.0, 18.0)
        )


def test_cambridge_accepts_jpg_files(tmp_path):
    train = {"seq1/frame00001.jpg": look_at((0, -5, 1), (0, 0, 0))}
    test = {"seq1/frame00002.jpg": look_at((1, -5, 1), (0, 0, 0))}
    write_cambridge(tmp_path, train, test, nvm_ext=".jpg")
    # a list that says .png where the file on disk is .jpg is resolved too
    path = tmp_path / "dataset_test.txt"
    path.write_text(path.read_text().replace("frame00002.jpg", "frame00002.png"))
    got = by_name(cambridge.read(tmp_path))
    assert sorted(got) == ["seq1/frame00001.jpg", "seq1/frame00002.jpg"]
    assert all(r.camera is not None for r in got.values())


def test_cambridge_nvm_fixedk_width_scales_focal(tmp_path):
    train, test = _cambridge_views()
    # the NVM was made at twice the width of the files on disk (64 px)
    write_cambridge(tmp_path, train, test, nvm_fixedk_width=128.0)
    for r in cambridge.read(tmp_path).images:
        assert r.camera is not None
        np.testing.assert_allclose(r.camera.params, (25.0, 32.0, 18.0), atol=1e-12)


def test_cambridge_without_nvm_has_no_intrinsics(tmp_path, caplog):
    train, test = _cambridge_views()
    write_cambridge(tmp_path, train, test, nvm=False)
    with caplog.at_level(logging.WARNING):
        recs = cambridge.read(tmp_path)
    assert "reconstruction.nvm" in caplog.text
    assert len(recs.images) == 5
    assert all(r.camera is None for r in recs.images)
    assert all(r.cam_from_world is not None for r in recs.images)


def test_cambridge_bad_input_names_the_file(tmp_path):
    train, test = _cambridge_views()
    write_cambridge(tmp_path, train, test)
    replace_line(tmp_path / "dataset_train.txt", 5, "seq1/frame00002.png 1 2 3 1 0 0")
    with pytest.raises(ValueError, match=r"dataset_train\.txt:5"):
        cambridge.read(tmp_path)
    replace_line(tmp_path / "dataset_train.txt", 5, "seq1/frame00002.png 1 2 x 1 0 0 0")
    with pytest.raises(ValueError, match=r"dataset_train\.txt:5"):
        cambridge.read(tmp_path)
    write_cambridge(tmp_path, train, test)
    (tmp_path / "dataset_test.txt").unlink()
    with pytest.raises(FileNotFoundError, match="dataset_test.txt"):
        cambridge.read(tmp_path)


def test_cambridge_missing_image_names_it(tmp_path):
    train, test = _cambridge_views()
    write_cambridge(tmp_path, train, test)
    (tmp_path / "seq2" / "frame00002.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"seq2/frame00002\.png"):
        cambridge.read(tmp_path)


def test_cambridge_bad_nvm_names_the_file(tmp_path):
    train, test = _cambridge_views()
    write_cambridge(tmp_path, train, test)
    replace_line(tmp_path / "reconstruction.nvm", 5, "seq1/frame00002.jpg 40 1 0")
    with pytest.raises(ValueError, match=r"reconstruction\.nvm:5"):
        cambridge.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize(
    ("fname", "lineno", "index", "what"),
    [
        ("dataset_train.txt", 4, 1, "camera centre"),
        ("dataset_test.txt", 5, 3, "camera centre"),
        ("dataset_train.txt", 6, 4, "quaternion"),
        ("dataset_test.txt", 4, 7, "quaternion"),
    ],
)
def test_cambridge_rejects_non_finite_pose(tmp_path, fname, lineno, index, what, value):
    train, test = _cambridge_views()
    write_cambridge(tmp_path, train, test, absurd_train=1)  # absurd rows are still skipped
    path = tmp_path / fname
    if fname == "dataset_train.txt":
        lineno += 1  # after the absurd row
    replace_field(path, lineno, index, value)
    with pytest.raises(InputError, match=non_finite(f"{path}:{lineno}", what)):
        cambridge.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize(
    ("lineno", "index", "what"),
    [(6, 1, "focal length"), (1, 3, "FixedK calibration"), (1, 2, "FixedK calibration")],
    ids=["focal", "FixedK-cx", "FixedK-fx"],
)
def test_cambridge_rejects_non_finite_nvm_intrinsics(tmp_path, lineno, index, what, value):
    train, test = _cambridge_views()
    write_cambridge(tmp_path, train, test, nvm_fixedk_width=128.0)
    nvm = tmp_path / "reconstruction.nvm"
    replace_field(nvm, lineno, index, value)
    with pytest.raises(InputError, match=non_finite(f"{nvm}:{lineno}", what)):
        cambridge.read(tmp_path)


def test_cambridge_still_skips_absurd_centres(tmp_path, caplog):
    train, test = _cambridge_views()
    write_cambridge(tmp_path, train, test, absurd_train=2)
    path = tmp_path / "dataset_train.txt"
    replace_field(path, 7, 2, "-20000")  # seq1/frame00002.png: |c| > 10000
    with caplog.at_level(logging.WARNING):
        got = by_name(cambridge.read(tmp_path))
    assert "skipped 3 rows" in caplog.text
    assert sorted(got) == [
        "seq1/frame00001.png",
        "seq1/frame00003.png",
        "seq2/frame00001.png",
        "seq2/frame00002.png",
    ]
    assert all(r.cam_from_world is not None and r.camera is not None for r in got.values())


# --- 7-Scenes -------------------------------------------------------------------------------


def test_7scenes_round_trip_with_nested_zips(tmp_path):
    seqs = {
        1: ring_poses(2, radius=1.5),
        2: ring_poses(3, radius=2.0),
        3: ring_poses(2, radius=1.0),
    }
    write_7scenes(tmp_path, seqs, train=[2, 3], test=[1], zipped=[2])
    # seq-03 zipped without a top folder
    write_7scenes(
        tmp_path / "flat", {3: seqs[3]}, train=[3], test=[], zipped=[3], zip_top_folder=False
    )
    (tmp_path / "flat" / "seq-03.zip").rename(tmp_path / "seq-03.zip")
    shutil.rmtree(tmp_path / "seq-03")
    assert not (tmp_path / "seq-02").exists() and not (tmp_path / "seq-03").exists()

    recs = sevenscenes.read(tmp_path)
    assert (tmp_path / "seq-02").is_dir() and (tmp_path / "seq-03").is_dir()
    assert not list(tmp_path.glob(".seq-*"))  # no temporary folder left behind
    assert recs.units == "m"
    assert recs.depth_scale == 0.001
    assert recs.extra == {"depth_registered_to_color": False, "depth_focal": 585.0}
    got = by_name(recs)
    assert len(got) == 7
    for n, poses in seqs.items():
        for k, pose in enumerate(poses):
            name = f"seq-{n:02d}/frame-{k:06d}.color.png"
            r = got[name]
            assert r.split == ("query" if n == 1 else "train")
            assert r.source == tmp_path / name
            assert r.depth == tmp_path / f"seq-{n:02d}/frame-{k:06d}.depth.png"
            assert_same_pose(r.cam_from_world, pose, atol=1e-8)
            assert r.camera == Camera(
                model="PINHOLE", width=640, height=480, params=(525.0, 525.0, 320.0, 240.0)
            )
    # a second read uses the extracted folders
    assert len(sevenscenes.read(tmp_path).images) == 7


def test_7scenes_pose_file_is_camera_to_world(tmp_path):
    write_7scenes(tmp_path, {1: [look_at((0, 0, 0), (0, 0, 1), up=(0, -1, 0))]}, [1], [])
    a = np.radians(30)
    R_c2w = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    c = np.array([1.0, 2.0, 3.0])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R_c2w, c
    np.savetxt(tmp_path / "seq-01" / "frame-000000.pose.txt", M)
    pose = sevenscenes.read(tmp_path).images[0].cam_from_world
    assert pose is not None
    np.testing.assert_allclose(pose.center, c, atol=1e-12)
    np.testing.assert_allclose(pose.viewing_direction, R_c2w[:, 2], atol=1e-12)
    np.testing.assert_allclose(pose.R, R_c2w.T, atol=1e-12)
    np.testing.assert_allclose(pose.t, -R_c2w.T @ c, atol=1e-12)


def test_7scenes_refuses_unsafe_zip_members(tmp_path):
    write_7scenes(tmp_path, {1: ring_poses(1)}, [1], [])
    with zipfile.ZipFile(tmp_path / "seq-02.zip", "w") as zf:
        zf.writestr("seq-02/frame-000000.color.png", b"")
        zf.writestr("../evil.txt", b"x")
    (tmp_path / "TestSplit.txt").write_text("sequence2\n")
    with pytest.raises(ValueError, match=r"seq-02\.zip"):
        sevenscenes.read(tmp_path)
    assert not (tmp_path.parent / "evil.txt").exists()
    assert not (tmp_path / "seq-02").exists()


def test_7scenes_bad_input_names_the_file(tmp_path):
    write_7scenes(tmp_path, {1: ring_poses(2)}, [1], [])
    pose_file = tmp_path / "seq-01" / "frame-000001.pose.txt"
    replace_line(pose_file, 3, "0 0 1")
    with pytest.raises(ValueError, match=r"frame-000001\.pose\.txt:3"):
        sevenscenes.read(tmp_path)
    (tmp_path / "TrainSplit.txt").write_text("sequence1\nseq 2\n")
    with pytest.raises(ValueError, match=r"TrainSplit\.txt:2"):
        sevenscenes.read(tmp_path)
    (tmp_path / "TrainSplit.txt").write_text("sequence1\nsequence4\n")
    with pytest.raises(FileNotFoundError, match="seq-04"):
        sevenscenes.read(tmp_path)
    (tmp_path / "TestSplit.txt").unlink()
    with pytest.raises(FileNotFoundError, match=r"TestSplit\.txt"):
        sevenscenes.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize(
    ("lineno", "index"), [(1, 0), (2, 3), (4, 3)], ids=["rotation", "translation", "last-row"]
)
def test_7scenes_rejects_non_finite_pose(tmp_path, lineno, index, value):
    write_7scenes(tmp_path, {1: ring_poses(2)}, [1], [])
    pose_file = tmp_path / "seq-01" / "frame-000001.pose.txt"
    replace_field(pose_file, lineno, index, value)
    with pytest.raises(InputError, match=non_finite(f"{pose_file}:{lineno}", "pose")):
        sevenscenes.read(tmp_path)


def test_7scenes_missing_pose_file_means_no_ground_truth(tmp_path, caplog):
    poses = ring_poses(2)
    write_7scenes(tmp_path, {1: poses}, [1], [])
    (tmp_path / "seq-01" / "frame-000001.pose.txt").unlink()
    with caplog.at_level(logging.WARNING):
        r0, r1 = sevenscenes.read(tmp_path).images
    assert "1 frames without" in caplog.text
    assert r1.name == "seq-01/frame-000001.color.png"
    assert r1.cam_from_world is None and r1.camera is not None and r1.split == "train"
    assert_same_pose(r0.cam_from_world, poses[0], atol=1e-8)


# --- COLMAP model ---------------------------------------------------------------------------


def _colmap_views():
    poses = ring_poses(3, radius=4.0)
    cams = [
        Camera(model="PINHOLE", width=40, height=30, params=(50.0, 52.0, 20.5, 14.5)),
        Camera(
            model="OPENCV",
            width=48,
            height=32,
            params=(60.0, 61.0, 24.0, 16.0, 0.01, -0.002, 0.0005, -0.0003),
        ),
        Camera(model="SIMPLE_RADIAL", width=40, height=30, params=(55.0, 20.0, 15.0, -0.03)),
    ]
    names = ["a.jpg", "sub/b.jpg", "c.png"]
    return list(zip(names, poses, cams, strict=True))


@pytest.mark.parametrize(("model_dir", "binary"), [("sparse/0", True), ("sparse", False)])
def test_colmap_round_trip(tmp_path, model_dir, binary):
    views = _colmap_views()
    write_colmap(tmp_path, views, model_dir=model_dir, binary=binary, extra_images=["z/extra.png"])
    recs = colmap_model.read(tmp_path)
    assert recs.units == "model units"
    got = by_name(recs)
    assert sorted(got) == ["a.jpg", "c.png", "sub/b.jpg", "z/extra.png"]
    for name, pose, cam in views:
        r = got[name]
        assert r.split is None
        assert r.source == tmp_path / "images" / name
        assert_same_pose(r.cam_from_world, pose, atol=1e-9)
        assert r.camera is not None
        assert (r.camera.model, r.camera.width, r.camera.height) == (
            cam.model,
            cam.width,
            cam.height,
        )
        np.testing.assert_allclose(r.camera.params, cam.params, atol=1e-12)
    assert got["z/extra.png"].cam_from_world is None and got["z/extra.png"].camera is None


def test_colmap_unsupported_camera_model(tmp_path, caplog):
    pose = look_at((0, -3, 0), (0, 0, 0))
    write_colmap(
        tmp_path,
        [
            (
                "a.jpg",
                pose,
                Camera(model="PINHOLE", width=40, height=30, params=(50.0, 50.0, 20.0, 15.0)),
            )
        ],
    )
    rec = pycolmap.Reconstruction(str(tmp_path / "sparse/0"))
    cam = pycolmap.Camera.create_from_model_name(1, "OPENCV_FISHEYE", 50.0, 40, 30)
    rec.cameras[1] = cam
    rec.write_binary(str(tmp_path / "sparse/0"))
    with caplog.at_level(logging.WARNING):
        (r,) = colmap_model.read(tmp_path).images
    assert "OPENCV_FISHEYE" in caplog.text
    assert r.camera is None
    assert_same_pose(r.cam_from_world, pose)


def test_colmap_missing_model_names_the_folder(tmp_path):
    write_image(tmp_path / "images" / "a.jpg", 8, 8)
    with pytest.raises(FileNotFoundError, match="sparse"):
        colmap_model.read(tmp_path)
    (tmp_path / "no_images" / "sparse").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="no_images/images"):
        colmap_model.read(tmp_path / "no_images")


@pytest.mark.parametrize("value", [float(v) for v in NON_FINITE])
@pytest.mark.parametrize("where", ["rotation", "translation", "camera"])
def test_colmap_rejects_non_finite_model(tmp_path, where, value):
    write_colmap(tmp_path, _colmap_views())
    model_dir = tmp_path / "sparse" / "0"
    rec = pycolmap.Reconstruction(str(model_dir))
    if where == "camera":  # k1 of the OPENCV camera of sub/b.jpg
        cam = rec.cameras[2]
        params = cam.params.copy()
        params[4] = value
        cam.params = params
        pattern = non_finite(f"{model_dir}: camera 2", "OPENCV parameter")
    else:
        frame = rec.frames[rec.images[2].frame_id]
        T = frame.rig_from_world
        q, t = T.rotation.quat.copy(), T.translation.copy()  # q: x, y, z, w
        if where == "rotation":
            q[1] = value
        else:
            t[2] = value
        frame.rig_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(q), t)
        pattern = non_finite(f"{model_dir}: image 'sub/b.jpg'", "pose")
    rec.write_binary(str(model_dir))
    with pytest.raises(InputError, match=pattern):
        colmap_model.read(tmp_path)


# --- Bundler --------------------------------------------------------------------------------


def _bundler_cams():
    target = np.array([0.5, 0.2, 0.1])
    return [
        ("images/0001.jpg", BundlerCamera.looking_at(90.0, -0.05, 0.01, (3, -6, 1), target)),
        ("images/0002.jpg", None),  # unregistered
        ("images/0003.jpg", BundlerCamera.looking_at(70.0, 0.02, -0.004, (-4, -5, 2), target)),
    ]


@pytest.mark.parametrize("undistorted", [False, True])
def test_bundler_conversion_projects_to_the_same_pixels(tmp_path, undistorted):
    """Bundler cameras become RADIAL, or SIMPLE_PINHOLE where k1 = k2 = 0 (which COLMAP's
    undistortion copies instead of cropping and resampling); either lands on the same pixels."""
    cams = _bundler_cams()
    if undistorted:
        target = np.array([0.5, 0.2, 0.1])
        cams.append(("images/0004.jpg", BundlerCamera.looking_at(60.0, 0, 0, (-2, -6, 1), target)))
    write_bundler(tmp_path, cams, bundle_path="notredame.out", size=(80, 60))
    recs = bundler.read(tmp_path)
    assert recs.units == "model units"
    got = by_name(recs)
    assert sorted(got) == ["0001.jpg", "0002.jpg", "0003.jpg"] + ["0004.jpg"] * undistorted
    models = {r.camera.model for r in got.values() if r.camera is not None}
    assert models == ({"RADIAL", "SIMPLE_PINHOLE"} if undistorted else {"RADIAL"})
    assert got["0002.jpg"].cam_from_world is None and got["0002.jpg"].camera is None
    rng = np.random.default_rng(0)
    X = np.array([0.5, 0.2, 0.1]) + rng.uniform(-1.0, 1.0, size=(50, 3))
    for listed, bc in cams:
        if bc is None:
            continue
        r = got[listed.removeprefix("images/")]
        assert r.source == tmp_path / listed
        pose, cam = r.cam_from_world, r.camera
        assert pose is not None and cam is not None
        # same centre; Bundler looks down its -z axis
        np.testing.assert_allclose(pose.center, -bc.R.T @ bc.t, atol=1e-9)
        np.testing.assert_allclose(pose.viewing_direction, -bc.R[2], atol=1e-12)
        if bc.k1 == bc.k2 == 0.0:  # undistorted: a pinhole camera
            assert (cam.model, cam.width, cam.height) == ("SIMPLE_PINHOLE", 80, 60)
            np.testing.assert_allclose(cam.params, (bc.f, 40.0, 30.0), atol=1e-12)
        else:
            assert (cam.model, cam.width, cam.height) == ("RADIAL", 80, 60)
            np.testing.assert_allclose(cam.params, (bc.f, 40.0, 30.0, bc.k1, bc.k2), atol=1e-12)
        # every point is in front of the converted camera and lands on the Bundler pixel,
        # by the formula and by COLMAP's own camera model
        Xc = pose.transform(X)
        assert np.all(Xc[:, 2] > 0)
        want = bc.project(X, 80, 60)
        pc = pycolmap.Camera.create_from_model_name(1, cam.model, 1.0, 80, 60)
        pc.params = list(cam.params)
        np.testing.assert_allclose(pc.img_from_cam(Xc), want, atol=1e-9)
        p = Xc[:, :2] / Xc[:, 2:3]
        n2 = (p**2).sum(1)
        rad = 1 + bc.k1 * n2 + bc.k2 * n2**2
        np.testing.assert_allclose(40 + bc.f * p[:, 0] * rad, want[:, 0], atol=1e-9)
        np.testing.assert_allclose(30 + bc.f * p[:, 1] * rad, want[:, 1], atol=1e-9)


@pytest.mark.parametrize("bundle_path", ["bundle.out", "bundle/bundle.out", "scene.out"])
def test_bundler_finds_the_bundle_file(tmp_path, bundle_path):
    write_bundler(tmp_path, _bundler_cams(), bundle_path=bundle_path, list_focal=False)
    assert sum(r.cam_from_world is not None for r in bundler.read(tmp_path).images) == 2


def test_bundler_bad_input_names_the_file(tmp_path):
    write_bundler(tmp_path, _bundler_cams(), bundle_path="a.out")
    (tmp_path / "b.out").write_text("# Bundle file v0.3\n0 0\n")
    with pytest.raises(ValueError, match="a.out"):
        bundler.read(tmp_path)
    (tmp_path / "b.out").unlink()
    bundle = tmp_path / "a.out"
    replace_line(bundle, 5, "0.1 0.2")  # camera 0, second rotation row
    with pytest.raises(ValueError, match=r"a\.out:5"):
        bundler.read(tmp_path)
    write_bundler(tmp_path, _bundler_cams()[:2], bundle_path="a.out")
    (tmp_path / "list.txt").write_text("images/0001.jpg\nimages/0002.jpg\nimages/0003.jpg\n")
    with pytest.raises(ValueError, match="list.txt"):
        bundler.read(tmp_path)
    (tmp_path / "list.txt").write_text("images/0001.jpg 0\nimages/0002.jpg\n")
    with pytest.raises(ValueError, match=r"list\.txt:1"):
        bundler.read(tmp_path)
    (tmp_path / "list.txt").write_text("images/0001.jpg\nimages/0002.jpg\n")
    bundle.unlink()
    with pytest.raises(FileNotFoundError, match="bundle.out"):
        bundler.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize(
    ("lineno", "index", "what"),
    [
        (3, 0, "camera 0: f k1 k2"),
        (3, 2, "camera 0: f k1 k2"),
        (8, 1, "camera 1: f k1 k2"),  # an unregistered camera (zeros) too
        (5, 1, "camera 0: rotation row 2"),
        (17, 2, "camera 2: translation"),
        (2, 1, "<num_cameras> <num_points>"),
    ],
    ids=["focal", "k2", "unregistered", "rotation", "translation", "counts"],
)
def test_bundler_rejects_non_finite_bundle_values(tmp_path, lineno, index, what, value):
    write_bundler(tmp_path, _bundler_cams())
    bundle = tmp_path / "bundle.out"
    replace_field(bundle, lineno, index, value)
    with pytest.raises(InputError, match=non_finite(f"{bundle}:{lineno}", what)):
        bundler.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
def test_bundler_rejects_non_finite_list_focal(tmp_path, value):
    write_bundler(tmp_path, _bundler_cams())
    list_path = tmp_path / "list.txt"
    replace_field(list_path, 2, 2, value)
    with pytest.raises(InputError, match=non_finite(f"{list_path}:2", "focal")):
        bundler.read(tmp_path)


# --- Strecha --------------------------------------------------------------------------------

K_OFF_CENTRE = np.array([[80.0, 0.0, 45.25], [0.0, 81.0, 30.75], [0.0, 0.0, 1.0]])


def test_strecha_round_trip(tmp_path):
    poses = ring_poses(4, radius=10.0)
    write_strecha(tmp_path, poses, K_OFF_CENTRE, size=(96, 64))
    recs = strecha_mod.read(tmp_path)
    assert recs.units == "m"
    assert [r.name for r in recs.images] == [f"{k:04d}.jpg" for k in range(4)]
    for r, pose in zip(recs.images, poses, strict=True):
        assert r.split is None
        # the fixture writes 17 digits; the reader re-orthonormalises R
        assert_same_pose(r.cam_from_world, pose, atol=1e-9)
        # integer pixel centres -> COLMAP's +0.5
        assert r.camera == Camera(
            model="PINHOLE", width=96, height=64, params=(80.0, 81.0, 45.75, 31.25)
        )


def test_strecha_camera_file_rotation_is_camera_to_world(tmp_path):
    # a camera at C looking along world +x, image down = world -z
    write_strecha(tmp_path, [look_at((0, 0, 0), (1, 0, 0))], K_OFF_CENTRE)
    cam_file = tmp_path / "gt_dense_cameras" / "0000.jpg.camera"
    R_c2w = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns x, y, z
    lines = cam_file.read_text().splitlines()
    lines[4:8] = [" ".join(map(str, row)) for row in R_c2w] + ["1.5 -2 3"]
    cam_file.write_text("\n".join(lines) + "\n")
    pose = strecha_mod.read(tmp_path).images[0].cam_from_world
    assert pose is not None
    np.testing.assert_allclose(pose.center, [1.5, -2, 3], atol=1e-12)
    np.testing.assert_allclose(pose.viewing_direction, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pose.R[1], [0, 0, -1], atol=1e-12)


def test_strecha_image_without_camera_file(tmp_path, caplog):
    write_strecha(tmp_path, ring_poses(2), K_OFF_CENTRE)
    (tmp_path / "gt_dense_cameras" / "0001.jpg.camera").unlink()
    with caplog.at_level(logging.WARNING):
        r0, r1 = strecha_mod.read(tmp_path).images
    assert "no camera file" in caplog.text
    assert r0.cam_from_world is not None and r1.cam_from_world is None
    assert r1.camera == r0.camera  # from K.txt


def test_strecha_bad_input_names_the_file(tmp_path):
    write_strecha(tmp_path, ring_poses(2), K_OFF_CENTRE, size=(96, 64))
    cam_file = tmp_path / "gt_dense_cameras" / "0001.jpg.camera"
    good = cam_file.read_text()
    cam_file.write_text(good.replace("96 64", "3072 2048"))
    with pytest.raises(ValueError, match=r"0001\.jpg\.camera.*3072x2048"):
        strecha_mod.read(tmp_path)
    replace_line(cam_file, 6, "0.1 0.2 nan?")
    with pytest.raises(ValueError, match=r"0001\.jpg\.camera:6"):
        strecha_mod.read(tmp_path)
    cam_file.write_text("\n".join(good.splitlines()[:7]) + "\n")
    with pytest.raises(ValueError, match=r"0001\.jpg\.camera"):
        strecha_mod.read(tmp_path)

    shutil.rmtree(tmp_path / "gt_dense_cameras")
    with pytest.raises(FileNotFoundError, match="gt_dense_cameras"):
        strecha_mod.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize(
    ("lineno", "index", "what"),
    [
        (1, 0, "K"),
        (2, 2, "K"),
        (4, 1, "radial distortion"),
        (6, 1, "R"),
        (8, 2, "camera centre"),
        (9, 0, "image size"),
    ],
    ids=["focal", "principal-point", "distortion", "rotation", "centre", "size"],
)
def test_strecha_rejects_non_finite_camera_file(tmp_path, lineno, index, what, value):
    write_strecha(tmp_path, ring_poses(2), K_OFF_CENTRE)
    cam_file = tmp_path / "gt_dense_cameras" / "0001.jpg.camera"
    replace_field(cam_file, lineno, index, value)
    with pytest.raises(InputError, match=non_finite(f"{cam_file}:{lineno}", what)):
        strecha_mod.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
def test_strecha_rejects_non_finite_K_txt(tmp_path, value):
    write_strecha(tmp_path, ring_poses(2), K_OFF_CENTRE)
    k_path = tmp_path / "images" / "K.txt"
    replace_field(k_path, 2, 1, value)
    with pytest.raises(InputError, match=non_finite(f"{k_path}:2", "K")):
        strecha_mod.read(tmp_path)


# --- Middlebury -----------------------------------------------------------------------------


def test_middlebury_round_trip(tmp_path):
    poses = ring_poses(3, radius=0.6, height=0.2, target=(0.0, 0.0, 0.0))
    K = np.array([[1520.4, 0.0, 302.32], [0.0, 1525.9, 246.87], [0.0, 0.0, 1.0]])
    write_middlebury(
        tmp_path,
        poses,
        K,
        size=(64, 48),
        bbox=((-0.023121, -0.038009, -0.091940), (0.078626, 0.121636, -0.017395)),
    )
    recs = middlebury.read(tmp_path)
    assert recs.units == "m"
    assert recs.extra == {
        "bounding_box": [[-0.023121, -0.038009, -0.091940], [0.078626, 0.121636, -0.017395]]
    }
    assert [r.name for r in recs.images] == [
        "templeR0001.png",
        "templeR0002.png",
        "templeR0003.png",
    ]
    for r, pose in zip(recs.images, poses, strict=True):
        assert r.split is None
        assert_same_pose(r.cam_from_world, pose, atol=1e-9)
        assert r.camera is not None
        assert (r.camera.model, r.camera.width, r.camera.height) == ("PINHOLE", 64, 48)
        np.testing.assert_allclose(r.camera.params, (1520.4, 1525.9, 302.82, 247.37), atol=1e-12)


def test_middlebury_without_readme_and_extra_images(tmp_path):
    write_middlebury(tmp_path, ring_poses(2, radius=0.6), np.eye(3) * 100, bbox=None)
    write_image(tmp_path / "other.png", 8, 8)
    recs = middlebury.read(tmp_path)
    assert recs.extra == {}
    got = by_name(recs)
    assert got["other.png"].cam_from_world is None
    assert got["templeR0002.png"].cam_from_world is not None


def test_middlebury_bad_input_names_the_file(tmp_path):
    write_middlebury(tmp_path, ring_poses(3, radius=0.6), np.eye(3) * 100, prefix="dinoR")
    par = tmp_path / "dinoR_par.txt"
    replace_line(par, 1, "4")
    with pytest.raises(ValueError, match=r"dinoR_par\.txt"):
        middlebury.read(tmp_path)
    replace_line(par, 1, "3")
    replace_line(par, 3, "dinoR0002.png 1 2 3")
    with pytest.raises(ValueError, match=r"dinoR_par\.txt:3"):
        middlebury.read(tmp_path)
    par.unlink()
    with pytest.raises(FileNotFoundError, match=r"_par\.txt"):
        middlebury.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize(
    ("index", "what"),
    [(1, "K"), (3, "K"), (11, "R"), (21, "t")],
    ids=["focal", "principal-point", "rotation", "translation"],
)
def test_middlebury_rejects_non_finite_values(tmp_path, index, what, value):
    write_middlebury(tmp_path, ring_poses(3, radius=0.6), np.eye(3) * 100, prefix="dinoR")
    par = tmp_path / "dinoR_par.txt"
    replace_field(par, 3, index, value)
    with pytest.raises(InputError, match=non_finite(f"{par}:3", what)):
        middlebury.read(tmp_path)


# --- folder ---------------------------------------------------------------------------------


def test_folder_lists_images_recursively(tmp_path):
    for name in ["b.JPG", "a/2.png", "a/10.tif", "c.jpeg", "d.bmp", "e.TIFF", ".hidden/x.png"]:
        write_image(tmp_path / name, 8, 6)
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "a" / "cloud.ply").write_text("x")
    recs = folder.read(tmp_path)
    assert recs.units == "model units"
    assert [r.name for r in recs.images] == [
        "a/10.tif",
        "a/2.png",
        "b.JPG",
        "c.jpeg",
        "d.bmp",
        "e.TIFF",
    ]
    for r in recs.images:
        assert r.source == tmp_path / r.name
        assert r.split is None and r.cam_from_world is None and r.camera is None


def test_folder_errors_name_the_root(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("x")
    with pytest.raises(ValueError, match="empty"):
        folder.read(tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match="missing"):
        folder.read(tmp_path / "missing")


# --- synthetic scene ------------------------------------------------------------------------

SYNTHETIC_CAMERA = Camera(
    model="PINHOLE", width=640, height=480, params=(525.0, 526.0, 320.0, 240.0)
)


def _synthetic_views():
    poses = ring_poses(3, radius=8.0)
    return [
        ("train/0000.jpg", "train", poses[0]),
        ("train/0001.jpg", "train", poses[1]),
        ("query/0000.jpg", "query", poses[2]),
    ]


def test_synthetic_reader_on_a_small_fixture(tmp_path):
    views = _synthetic_views()
    write_synthetic(tmp_path, views, SYNTHETIC_CAMERA)
    recs = synthetic_mod.read(tmp_path)
    assert recs.units == "m" and recs.depth_scale == 0.001
    for r, (name, split, pose) in zip(recs.images, views, strict=True):
        assert (r.name, r.split, r.source) == (name, split, tmp_path / "images" / name)
        assert_same_pose(r.cam_from_world, pose, atol=1e-9)
        assert r.camera == SYNTHETIC_CAMERA


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize("column", [3, 8], ids=["quaternion", "translation"])
def test_synthetic_rejects_non_finite_pose(tmp_path, column, value):
    _, poses_path = write_synthetic(tmp_path, _synthetic_views(), SYNTHETIC_CAMERA)
    replace_field(poses_path, 3, column, value, sep=",")
    pattern = non_finite(f"{poses_path}:3", "image 'train/0001.jpg': pose")
    with pytest.raises(InputError, match=pattern):
        synthetic_mod.read(tmp_path)


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize("key", ["fx", "cy", "width"])
def test_synthetic_rejects_non_finite_intrinsics(tmp_path, key, value):
    meta_path, _ = write_synthetic(tmp_path, _synthetic_views(), SYNTHETIC_CAMERA)
    meta = json.loads(meta_path.read_text())
    meta[key] = float(value)
    meta_path.write_text(json.dumps(meta))  # NaN / Infinity / -Infinity, as json writes them
    with pytest.raises(InputError, match=non_finite(meta_path, repr(key))):
        synthetic_mod.read(tmp_path)
