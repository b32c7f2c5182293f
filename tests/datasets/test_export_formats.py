"""Round trips of :mod:`descloc.datasets.export_formats`: a normalised dataset exported as each
paper format's archive, extracted as the workflow extracts downloads, read back by the format's
reader and split as ingestion splits, gives the same images (bytes), poses, intrinsics and
split; cameras a format cannot express are refused; the archives are deterministic."""

from __future__ import annotations

import hashlib
import io
import os
import re
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from fixtures.dataset_files import normalized_outputs
from fixtures.format_fixtures import look_at
from fixtures.options import split_config
from PIL import Image

from descloc.data import (
    Camera,
    DatasetRecords,
    ImageRecord,
    read_cameras,
    read_gt_poses,
    read_split,
)
from descloc.datasets import get_reader
from descloc.datasets.export_formats import DEFAULT_ROOTS, export_dataset, main
from descloc.datasets.export_writers import general_params
from descloc.datasets.normalized import write_normalized
from descloc.datasets.split import assign_split
from descloc.errors import InputError
from descloc.steps import extract, ingest
from descloc.utils.geometry import Pose

ATOL = 1e-12  # the exporter writes every number exactly (17 significant digits)


# --------------------------------------------------------------------------- a dataset


def write_picture(path: Path, width: int, height: int, seed: int) -> Path:
    """A small image (PNG or JPEG by suffix) that compresses well: a flat colour with a random
    patch, different for every seed."""
    rng = np.random.default_rng(seed)
    arr = np.empty((height, width, 3), dtype=np.uint8)
    arr[:] = rng.integers(0, 255, size=3, dtype=np.uint8)
    arr[:8, :8] = rng.integers(0, 255, size=(8, 8, 3), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path, format="JPEG" if path.suffix == ".jpg" else "PNG")
    return path


def pose_of(k: int) -> Pose:
    """A non-identity pose, different for every k."""
    a = 0.7 * k + 0.3
    centre = (4.0 * np.cos(a), 3.0 * np.sin(a), 1.2 + 0.1 * k)
    return look_at(centre, (0.3, -0.2, 0.5 + 0.05 * k))


def make_dataset(
    tmp: Path,
    views: list[tuple[str, str, Camera | None, bool]],
    *,
    size: tuple[int, int],
    depth: set[str] = frozenset(),
) -> Path:
    """A normalised dataset (``write_normalized``, images copied) of ``views``: (name,
    split, camera, posed); images in ``depth`` get a depth map in millimetres (0 = none)."""
    records = []
    for k, (name, split, camera, posed) in enumerate(views):
        src = write_picture(tmp / "src" / name, *size, seed=k)
        rec = ImageRecord(name=name, source=src, split=split, camera=camera)
        rec.cam_from_world = pose_of(k) if posed else None
        if name in depth:
            d = np.full((size[1], size[0]), 1000 + 37 * k, dtype=np.uint16)
            d[:5] = 0  # no depth
            d[5, :3] = (1, 65534, 12345)
            rec.depth = tmp / "src" / f"{name}.depth.png"
            cv2.imwrite(str(rec.depth), d)
        records.append(rec)
    units = DatasetRecords(images=records, units="m", depth_scale=0.001 if depth else None)
    return write_normalized(tmp / "dataset", name="t", fmt="synthetic", records=units, link=False)


def pinhole(f: float, w: int, h: int, fy: float | None = None) -> Camera:
    return Camera(model="PINHOLE", width=w, height=h, params=(f, fy or f, w / 2, h / 2))


def camera(model: str, w: int, h: int, *params: float) -> Camera:
    return Camera(model=model, width=w, height=h, params=params)


W, H = 64, 48
SEVEN = pinhole(525.0, 640, 480)
OPENCV = camera("OPENCV", W, H, 50, 52, 31, 23.5, 0.01, -0.02, 1e-3, 2e-3)
OPENCV_RADIAL = camera("OPENCV", W, H, 51, 51, W / 2, H / 2, 0.1, 0.2, 0, 0)  # = RADIAL

# format -> views, image size, images with depth
DATASETS = {
    "cambridge": (
        [
            ("a/0.png", "train", pinhole(40.0, W, H), True),
            ("a/1.png", "train", camera("SIMPLE_PINHOLE", W, H, 45.5, W / 2, H / 2), True),
            ("a/2.png", "query", pinhole(41.0, W, H), True),
            ("b/3.jpg", "train", pinhole(42.0, W, H), True),
            ("b/4.png", "query", None, True),  # no intrinsics: none read back
            ("b/5.png", "train", camera("OPENCV", W, H, 43, 43, W / 2, H / 2, 0, 0, 0, 0), True),
            ("top.png", "query", pinhole(44.0, W, H), True),
        ],
        (W, H),
        set(),
    ),
    "7scenes": (
        [  # two train and two test sequences; the stride must keep its phase across them
            ("s1/0000.png", "train", SEVEN, True),
            ("s1/0001.png", "train", SEVEN, False),  # no pose file: no ground truth
            ("s1/0002.png", "train", camera("SIMPLE_PINHOLE", 640, 480, 525, 320, 240), True),
            ("s1/0003.png", "query", SEVEN, True),
            ("s2/0000.png", "train", SEVEN, True),
            ("s2/0001.jpg", "train", SEVEN, True),  # not a PNG: converted
            ("s3/0000.png", "query", SEVEN, True),
            ("s3/0001.png", "query", SEVEN, True),
        ],
        (640, 480),
        {"s1/0000.png", "s1/0003.png", "s3/0001.png"},
    ),
    "colmap": (
        [
            ("a/0.png", "train", OPENCV, True),
            ("a/1.jpg", "train", camera("RADIAL", W, H, 49, 32, 24, 0.03, -0.01), True),
            ("a/2.png", "query", OPENCV, True),  # the same camera as a/0.png
            ("b/3.png", "train", None, False),  # in images/ only
            ("b/4.png", "query", pinhole(40.0, W, H, fy=41.0), True),
            ("c.png", "train", camera("SIMPLE_RADIAL", W, H, 47, 30, 20, 0.05), True),
        ],
        (W, H),
        set(),
    ),
    "bundler": (
        [
            ("0.jpg", "train", camera("RADIAL", W, H, 50, W / 2, H / 2, 0.01, -0.002), True),
            ("1.jpg", "query", camera("SIMPLE_RADIAL", W, H, 48, W / 2, H / 2, 0.03), True),
            ("2.png", "train", None, False),  # unregistered
            ("sub/3.png", "train", pinhole(55.0, W, H), True),
            ("sub/4.jpg", "query", OPENCV_RADIAL, True),
        ],
        (W, H),
        set(),
    ),
}


def dataset_for(tmp: Path, fmt: str) -> Path:
    views, size, depth = DATASETS[fmt]
    return make_dataset(tmp, views, size=size, depth=depth)


# --------------------------------------------------------------------------- the workflow


def workflow_split(fmt: str, out_dir: Path, stride: int) -> dict:
    """The dataset's ``split`` block as in config/datasets.yaml (complete, as the schema
    fills it): official for the formats that have one, else the exported query list."""
    strides = {"train": stride, "query": stride}
    if fmt in ("cambridge", "7scenes"):
        return split_config("official", stride=strides)
    return split_config("list", query_list=str(out_dir / "queries.txt"), stride=strides)


def extract_as_workflow(archive: Path, tmp: Path, *, nested: bool) -> Path:
    """Rule extract: the archive -> resources/{dataset}/extracted."""
    dest = tmp / "resources" / "t" / "extracted"
    extract.main({"dataset": "t", "nested": nested}, archives=[archive], extracted=dest)
    return dest


def read_names(out_dir: Path) -> pd.DataFrame:
    return pd.read_csv(out_dir / "names.csv", dtype=str)


def same_pose(got: Pose | None, want: Pose | None, atol: float = ATOL) -> None:
    assert (got is None) == (want is None)
    if want is not None:
        assert got is not None
        np.testing.assert_allclose(got.R, want.R, rtol=0, atol=atol)
        np.testing.assert_allclose(got.t, want.t, rtol=0, atol=atol * max(1, np.abs(want.t).max()))


def same_camera(got: Camera | None, want: Camera | None) -> None:
    """The same intrinsics (the model's name may differ: SIMPLE_PINHOLE = PINHOLE fx = fy)."""
    assert (got is None) == (want is None)
    if want is not None:
        assert got is not None
        assert (got.width, got.height) == (want.width, want.height)
        assert general_params(got) == general_params(want)


def run_roundtrip(fmt: str, tmp: Path, *, stride: int = 1, nested: bool = True):
    """Export, extract, read and split as the workflow does; check everything against the
    original dataset; return (dataset, export result, the kept records, the format root)."""
    dataset = dataset_for(tmp, fmt)
    out = tmp / "out"
    result = export_dataset(dataset, out, fmt, stride=stride)
    root = extract_as_workflow(result.archive, tmp, nested=nested) / DEFAULT_ROOTS[fmt]
    records = get_reader(fmt)(root)
    options = ingest._split_options(workflow_split(fmt, out, stride), root=root)
    kept = {r.name: r for r in assign_split(records.images, options, seed=0, dataset="t")}

    split = read_split(dataset / "split.csv")
    poses = read_gt_poses(dataset / "gt_poses.csv")
    cams = read_cameras(dataset / "cameras.csv")
    names = read_names(out)
    assert sorted(names.image) == sorted(split.image)  # every image, once
    assert sorted(names.exported) == sorted(kept)  # the reader + split give exactly these
    assert dict(zip(names.image, names.exported, strict=True)) == result.names
    split_of = dict(zip(split.image, split.split, strict=True))
    for image, exported, listed_split in names.itertuples(index=False):
        rec = kept[exported]
        assert rec.split == split_of[image] == listed_split
        same_pose(rec.cam_from_world, poses.get(image))
        same_camera(rec.camera, cams.get(image))
        original = (dataset / "images" / image).read_bytes()
        if fmt == "7scenes" and not image.endswith(".png"):  # converted to PNG: same pixels
            want = np.asarray(Image.open(io.BytesIO(original)).convert("RGB"))
            np.testing.assert_array_equal(np.asarray(Image.open(rec.source)), want)
        else:
            assert rec.source.read_bytes() == original
    queries = (out / "queries.txt").read_text().split()
    assert queries == sorted(names.exported[names.split == "query"])
    return dataset, result, kept, root


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize(
    "fmt,stride,nested",
    [
        ("cambridge", 1, False),
        ("7scenes", 10, True),  # as the heads entry: nested zips extracted by rule extract
        ("7scenes", 10, False),  # the reader extracts the seq-XX.zip itself
        ("7scenes", 1, True),
        ("colmap", 1, False),
        ("bundler", 1, False),
    ],
)
def test_roundtrip_through_extraction_reader_and_split(tmp_path, fmt, stride, nested):
    run_roundtrip(fmt, tmp_path, stride=stride, nested=nested)


@pytest.mark.parametrize("fmt", ["cambridge", "7scenes", "colmap", "bundler"])
def test_ingest_of_the_export_gives_the_same_normalised_dataset(tmp_path, fmt):
    """Rule extract then rule ingest, as for the paper's entries (7scenes: stride 10)."""
    stride = 10 if fmt == "7scenes" else 1
    dataset = dataset_for(tmp_path / "a", fmt)
    out = tmp_path / "out"
    export_dataset(dataset, out, fmt, stride=stride)
    extracted = extract_as_workflow(out / f"{DEFAULT_ROOTS[fmt]}.zip", tmp_path, nested=True)
    options = {
        "dataset": "t",
        "format": fmt,
        "split": workflow_split(fmt, out, stride),
        "seed": 0,
        "link_images": False,
    }
    again = tmp_path / "results" / "t" / "dataset"
    root = extracted / DEFAULT_ROOTS[fmt]
    ingest.main(options, source=extracted, root=root, **normalized_outputs(again))
    names = read_names(out)
    rename = dict(zip(names.image, names.exported, strict=True))

    def renamed(table: pd.DataFrame) -> pd.DataFrame:
        return (
            table.assign(image=table.image.map(rename)).sort_values("image").reset_index(drop=True)
        )

    pd.testing.assert_frame_equal(
        renamed(read_split(dataset / "split.csv")), read_split(again / "split.csv")
    )
    poses = read_gt_poses(dataset / "gt_poses.csv")
    poses_again = read_gt_poses(again / "gt_poses.csv")
    assert sorted(rename[n] for n in poses) == sorted(poses_again)
    for name, pose in poses.items():
        same_pose(poses_again[rename[name]], pose, atol=1e-9)  # the CSVs hold 10 digits
    cams, cams_again = read_cameras(dataset / "cameras.csv"), read_cameras(again / "cameras.csv")
    expected_cams = {rename[n]: c for n, c in cams.items()}
    if fmt == "7scenes":  # every 7-Scenes frame has the fixed intrinsics
        assert set(cams_again) == set(rename.values())
    else:
        assert set(cams_again) == set(expected_cams)
    for name, cam in expected_cams.items():
        same_camera(cams_again[name], cam)
    for image, exported in rename.items():
        if fmt != "7scenes" or image.endswith(".png"):  # 7scenes converts a JPEG to PNG
            assert (again / "images" / exported).read_bytes() == (
                dataset / "images" / image
            ).read_bytes()


def test_7scenes_stride_filler_frames_are_copies_the_stride_drops(tmp_path):
    dataset, result, kept, root = run_roundtrip("7scenes", tmp_path, stride=10, nested=True)
    frames = get_reader("7scenes")(root).images
    n_images = len(DATASETS["7scenes"][0])
    assert len(frames) == 10 * n_images
    by_name = {r.name: r for r in frames}
    for exported in result.names.values():
        seq, frame = re.fullmatch(r"(seq-\d\d)/frame-(\d{6})\.color\.png", exported).groups()
        assert int(frame) % 10 == 0
        image = by_name[exported]
        for j in range(1, 10):
            filler = by_name[f"{seq}/frame-{int(frame) + j:06d}.color.png"]
            assert filler.source.read_bytes() == image.source.read_bytes()
            assert filler.depth.read_bytes() == image.depth.read_bytes()
            same_pose(filler.cam_from_world, image.cam_from_world, atol=0)
            assert filler.split == image.split
            assert filler.name not in kept
    # the sequences: (folder, split), queries first within a folder
    assert (root / "TestSplit.txt").read_text() == "sequence1\nsequence4\n"
    assert (root / "TrainSplit.txt").read_text() == "sequence2\nsequence3\n"
    assert result.names["s1/0003.png"] == "seq-01/frame-000000.color.png"
    assert result.names["s1/0002.png"] == "seq-02/frame-000020.color.png"
    assert result.names["s2/0001.jpg"] == "seq-03/frame-000010.color.png"
    assert result.names["s3/0001.png"] == "seq-04/frame-000010.color.png"


def test_7scenes_depth_and_pose_files(tmp_path):
    dataset, result, kept, root = run_roundtrip("7scenes", tmp_path, stride=1)
    poses = read_gt_poses(dataset / "gt_poses.csv")
    depth_of = DATASETS["7scenes"][2]
    for image, exported in result.names.items():
        rec = kept[exported]
        got = cv2.imread(str(rec.depth), cv2.IMREAD_UNCHANGED)
        assert got.dtype == np.uint16 and got.shape == (480, 640)
        if image in depth_of:
            want = cv2.imread(str(dataset / "depth" / f"{image}.png"), cv2.IMREAD_UNCHANGED)
            want[want == 0] = 65535
            np.testing.assert_array_equal(got, want)
            assert got[5, 0] == 1 and got[5, 1] == 65534 and got[0, 0] == 65535
        else:
            assert (got == 65535).all()
        pose_file = rec.source.with_name(rec.source.name.replace(".color.png", ".pose.txt"))
        if image not in poses:
            assert not pose_file.exists()
            continue
        text = pose_file.read_text()
        lines = text.splitlines()
        assert len(lines) == 4 and text.endswith("\t\n")
        assert all(re.fullmatch(r"(-?\d\.\d{16}e[+-]\d{3}\t){4}", ln) for ln in lines)
        M = np.array([[float(v) for v in ln.split()] for ln in lines])
        np.testing.assert_allclose(M[:3, 3], poses[image].center, atol=ATOL)  # camera-to-world
        np.testing.assert_allclose(M[:3, :3], poses[image].R.T, atol=ATOL)
        np.testing.assert_array_equal(M[3], [0, 0, 0, 1])


# --------------------------------------------------------------------------- layouts


def members(archive: Path) -> list[str]:
    with zipfile.ZipFile(archive) as zf:
        return [i.filename for i in zf.infolist()]


def test_cambridge_layout(tmp_path):
    result = export_dataset(dataset_for(tmp_path, "cambridge"), tmp_path / "out", "cambridge")
    assert result.archive == tmp_path / "out" / "ShopFacade.zip"
    assert members(result.archive) == [
        "ShopFacade/",
        "ShopFacade/dataset_test.txt",
        "ShopFacade/dataset_train.txt",
        "ShopFacade/reconstruction.nvm",
        "ShopFacade/seq1/",  # (folder, split) = (., query): top.png
        "ShopFacade/seq1/frame00001.png",
        "ShopFacade/seq2/",  # (a, query)
        "ShopFacade/seq2/frame00001.png",
        "ShopFacade/seq3/",  # (a, train)
        "ShopFacade/seq3/frame00001.png",
        "ShopFacade/seq3/frame00002.png",
        "ShopFacade/seq4/",  # (b, query)
        "ShopFacade/seq4/frame00001.png",
        "ShopFacade/seq5/",  # (b, train): the JPEG stays a JPEG
        "ShopFacade/seq5/frame00001.jpg",
        "ShopFacade/seq5/frame00002.png",
    ]
    with zipfile.ZipFile(result.archive) as zf:
        train = zf.read("ShopFacade/dataset_train.txt").decode().splitlines()
        nvm = zf.read("ShopFacade/reconstruction.nvm").decode().splitlines()
    header = ["Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]", ""]
    assert train[:3] == header
    assert [ln.split()[0] for ln in train[3:]] == [
        "seq3/frame00001.png", "seq3/frame00002.png", "seq5/frame00001.jpg", "seq5/frame00002.png"
    ]  # fmt: skip
    assert nvm[0] == "NVM_V3" and nvm[2] == "6"  # b/4.png has no intrinsics
    cameras = [ln.split() for ln in nvm[3:9]]
    assert all(c[0].endswith(".jpg") for c in cameras)  # the real NVM's quirk
    assert {c[0]: float(c[1]) for c in cameras}["seq3/frame00002.jpg"] == 45.5


def test_7scenes_layout(tmp_path):
    result = export_dataset(dataset_for(tmp_path, "7scenes"), tmp_path / "out", "7scenes", stride=2)
    assert members(result.archive) == [
        "heads/",
        "heads/TestSplit.txt",
        "heads/TrainSplit.txt",
        "heads/seq-01.zip",
        "heads/seq-02.zip",
        "heads/seq-03.zip",
        "heads/seq-04.zip",
    ]
    with zipfile.ZipFile(result.archive) as zf:
        inner = zipfile.ZipFile(io.BytesIO(zf.read("heads/seq-02.zip")))
    frames = [f"seq-02/frame-{k:06d}" for k in range(6)]
    no_pose = {"seq-02/frame-000002", "seq-02/frame-000003"}  # s1/0001.png and its copy
    want = ["seq-02/"] + [
        f"{f}.{kind}" for f in frames for kind in ("color.png", "depth.png", "pose.txt")
        if not (kind == "pose.txt" and f in no_pose)
    ]  # fmt: skip
    assert inner.namelist() == want


def test_colmap_layout(tmp_path):
    result = export_dataset(dataset_for(tmp_path, "colmap"), tmp_path / "out", "colmap")
    assert members(result.archive) == [
        "south-building/",
        "south-building/images/",
        "south-building/images/a/",
        "south-building/images/a/0.png",
        "south-building/images/a/1.jpg",
        "south-building/images/a/2.png",
        "south-building/images/b/",
        "south-building/images/b/3.png",
        "south-building/images/b/4.png",
        "south-building/images/c.png",
        "south-building/sparse/",
        "south-building/sparse/cameras.bin",
        "south-building/sparse/images.bin",
        "south-building/sparse/points3D.bin",
    ]
    import pycolmap

    root = extract_as_workflow(result.archive, tmp_path, nested=False) / "south-building"
    rec = pycolmap.Reconstruction(str(root / "sparse"))
    assert rec.num_cameras() == 4  # a/0 and a/2 share theirs
    assert rec.num_reg_images() == 5 and rec.num_points3D() == 0


def test_bundler_layout(tmp_path):
    result = export_dataset(dataset_for(tmp_path, "bundler"), tmp_path / "out", "bundler")
    assert members(result.archive) == [
        "NotreDame/",
        "NotreDame/images/",
        "NotreDame/images/0.jpg",
        "NotreDame/images/1.jpg",
        "NotreDame/images/2.png",
        "NotreDame/images/sub/",
        "NotreDame/images/sub/3.png",
        "NotreDame/images/sub/4.jpg",
        "NotreDame/list.txt",
        "NotreDame/notredame.out",
    ]
    with zipfile.ZipFile(result.archive) as zf:
        listing = zf.read("NotreDame/list.txt").decode().splitlines()
        bundle = zf.read("NotreDame/notredame.out").decode().splitlines()
    assert listing == [
        "images/0.jpg 0 50.0", "images/1.jpg 0 48.0", "images/2.png",
        "images/sub/3.png 0 55.0", "images/sub/4.jpg 0 51.0",
    ]  # fmt: skip
    assert bundle[:2] == ["# Bundle file v0.3", "5 0"] and len(bundle) == 2 + 5 * 5
    assert bundle[12:17] == ["0 0 0"] * 5  # the unregistered camera
    f, k1, k2 = map(float, bundle[2].split())
    assert (f, k1, k2) == (50.0, 0.01, -0.002)
    # Bundler's camera looks down -z with y up: R_b = diag(1, -1, -1) R
    R_b = np.array([[float(v) for v in ln.split()] for ln in bundle[3:6]])
    np.testing.assert_allclose(R_b, np.diag([1.0, -1.0, -1.0]) @ pose_of(0).R, atol=1e-9)


# --------------------------------------------------------------------------- refusals


REFUSED = [
    ("cambridge", pinhole(40.0, W, H, fy=41.0), "fx == fy"),
    ("cambridge", camera("PINHOLE", W, H, 40, 40, 31.5, 24), "principal point"),
    ("cambridge", camera("SIMPLE_RADIAL", W, H, 40, W / 2, H / 2, 0.1), "distortion"),
    ("cambridge", pinhole(40.0, 2 * W, 2 * H), "on disk"),
    ("7scenes", pinhole(500.0, 640, 480), "fixed"),
    ("7scenes", camera("OPENCV", 640, 480, 525, 525, 320, 240, 0.1, 0, 0, 0), "fixed"),
    ("7scenes", None, "no intrinsics"),
    ("bundler", pinhole(40.0, W, H, fy=41.0), "fx == fy"),
    ("bundler", camera("OPENCV", W, H, 40, 40, W / 2, H / 2, 0.1, 0, 0.01, 0), "tangential"),
    ("bundler", camera("RADIAL", W, H, 40, W / 2 + 1, H / 2, 0.1, 0), "principal point"),
]


@pytest.mark.parametrize("fmt,cam,match", REFUSED)
def test_inexpressible_camera_is_refused_naming_the_image(tmp_path, fmt, cam, match):
    views, size, _ = DATASETS[fmt]
    views = list(views)
    name, split, _, posed = views[1]
    views[1] = (name, split, cam, posed)
    dataset = make_dataset(tmp_path, views, size=size)  # "on disk": a camera of another size
    out = tmp_path / "out"
    with pytest.raises(InputError, match=re.escape(repr(name))) as err:
        export_dataset(dataset, out, fmt)
    assert match in str(err.value)
    assert "\n" not in str(err.value)
    assert not out.exists()  # nothing written


@pytest.mark.parametrize(
    "fmt,change,match",
    [
        ("cambridge", "no pose", "no ground-truth pose"),
        ("colmap", "no pose", "a camera but no pose"),
        ("bundler", "no pose", "a camera but no pose"),
        ("colmap", "no camera", "a pose but no camera"),
        ("bundler", "no camera", "a pose but no camera"),
    ],
)
def test_image_the_format_cannot_hold_is_refused(tmp_path, fmt, change, match):
    views, size, _ = DATASETS[fmt]
    views = list(views)
    name, split, cam, posed = views[0]  # a train image
    views[0] = (name, split, None, posed) if change == "no camera" else (name, split, cam, False)
    dataset = make_dataset(tmp_path, views, size=size)
    with pytest.raises(InputError, match=re.escape(repr(name))) as err:
        export_dataset(dataset, tmp_path / "out", fmt)
    assert match in str(err.value)


def test_stride_only_for_7scenes_and_positive(tmp_path):
    dataset = dataset_for(tmp_path, "colmap")
    with pytest.raises(InputError, match="7scenes"):
        export_dataset(dataset, tmp_path / "out", "colmap", stride=10)
    with pytest.raises(InputError, match="stride"):
        export_dataset(dataset, tmp_path / "out", "7scenes", stride=0)


# --------------------------------------------------------------------------- determinism


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("fmt", ["cambridge", "7scenes", "colmap", "bundler"])
def test_two_exports_are_byte_identical(tmp_path, fmt):
    dataset = dataset_for(tmp_path, fmt)
    stride = 3 if fmt == "7scenes" else 1
    first = export_dataset(dataset, tmp_path / "one", fmt, stride=stride)
    for p in (dataset / "images").rglob("*"):  # other file times must not matter
        os.utime(p, (1.5e9, 1.5e9))
    second = export_dataset(dataset, tmp_path / "two", fmt, stride=stride)
    assert first.archive.read_bytes() == second.archive.read_bytes()
    assert first.sha256 == second.sha256 == sha256_of(first.archive)
    sha_file = first.archive.with_name(first.archive.name + ".sha256")
    assert sha_file.read_text().strip() == first.sha256
    for name in ("names.csv", "queries.txt"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    with zipfile.ZipFile(first.archive) as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
    # atomic: nothing but the outputs is left beside the archive
    assert sorted(p.name for p in (tmp_path / "one").iterdir()) == sorted(
        [first.archive.name, sha_file.name, "names.csv", "queries.txt"]
    )


# --------------------------------------------------------------------------- CLI


def test_cli_writes_the_archive_with_root_and_stride(tmp_path, capsys):
    dataset = dataset_for(tmp_path, "7scenes")
    out = tmp_path / "out"
    rc = main([str(dataset), str(out), "--format", "7scenes", "--root", "fire", "--stride", "10"])
    assert rc == 0
    archive = out / "fire.zip"
    assert members(archive)[0] == "fire/"
    assert capsys.readouterr().out.split() == [str(archive), sha256_of(archive)]
    assert (out / "fire.zip.sha256").read_text().strip() == sha256_of(archive)
    assert read_names(out).exported.str.fullmatch(r"seq-\d\d/frame-\d{5}0\.color\.png").all()


def test_cli_bad_input_is_one_line_naming_the_file_or_image(tmp_path, capsys):
    missing = tmp_path / "nothing"
    assert main([str(missing), str(tmp_path / "out"), "--format", "colmap"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(missing) in err
    views, size, _ = DATASETS["cambridge"]
    bad = pinhole(40.0, W, H, fy=39.0)
    views = [(n, s, bad if n == "a/1.png" else c, p) for n, s, c, p in views]
    dataset = make_dataset(tmp_path, views, size=size)
    assert main([str(dataset), str(tmp_path / "out"), "--format", "cambridge"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "'a/1.png'" in err
    assert not (tmp_path / "out").exists()
