"""Ingestion into the normalised layout, checked on the real local datasets through the files
it writes (split.csv, cameras.csv, gt_poses.csv, dataset.json)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fixtures.dataset_files import normalized_outputs
from fixtures.options import split_config

from descloc.data import images_in, read_cameras, read_gt_poses, read_split
from descloc.steps import ingest
from descloc.utils.geometry import project

EVERY_5TH = split_config("every_nth", step=5)


def ingest_real(data_root: Path, rel: str, fmt: str, out: Path) -> Path:
    root = data_root / rel
    if not root.is_dir():
        pytest.skip(f"{rel} not found at {root}: the real datasets live in ../shared/data")
    options = {"dataset": fmt, "format": fmt, "split": EVERY_5TH, "seed": 0, "scanner": None}
    return ingest.main(options, source=root, root=root, **normalized_outputs(out)).parent


def K(params: tuple[float, ...]) -> np.ndarray:
    fx, fy, cx, cy = params
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def test_herzjesu_normalised(data_root, tmp_path):
    out = ingest_real(data_root, "strecha/Herz-Jesus-P25", "strecha", tmp_path / "hj")
    split = read_split(out / "split.csv")
    assert len(split) == 25
    assert images_in(split, "query") == [
        "0000.jpg",
        "0005.jpg",
        "0010.jpg",
        "0015.jpg",
        "0020.jpg",
    ]
    poses = read_gt_poses(out / "gt_poses.csv")
    cams = read_cameras(out / "cameras.csv")
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["units"] == "m" and meta["counts"]["with_ground_truth"] == 25
    # camera centres come out exactly as the .camera files write them (line 8)
    for name, pose in poses.items():
        lines = data_root / "strecha/Herz-Jesus-P25/gt_dense_cameras" / f"{name}.camera"
        C = np.array(lines.read_text().split("\n")[7].split(), dtype=float)
        np.testing.assert_allclose(pose.center, C, atol=1e-6)
    # the other cameras' centres of the same sweep are in front of / beside each camera at a
    # sane depth, and the facade point where all optical axes meet projects inside every image
    P = np.stack([p.center for p in poses.values()])
    D = np.stack([p.viewing_direction for p in poses.values()])
    A = sum(np.eye(3) - np.outer(d, d) for d in D)
    b = sum((np.eye(3) - np.outer(d, d)) @ c for d, c in zip(D, P, strict=True))
    target = np.linalg.solve(A, b)
    for name, pose in poses.items():
        cam = cams[name]
        uv, z = project(K(cam.params), pose, target[None])
        assert z[0] > 2.0
        assert 0 <= uv[0, 0] <= cam.width and 0 <= uv[0, 1] <= cam.height, name
    assert (out / "images" / "0003.jpg").resolve().is_file()


def test_templering_normalised_bbox_projects_inside_every_image(data_root, tmp_path):
    out = ingest_real(data_root, "middlebury/templeRing", "middlebury", tmp_path / "tr")
    split = read_split(out / "split.csv")
    assert len(split) == 47
    assert (split.split == "query").sum() == 10
    meta = json.loads((out / "dataset.json").read_text())
    lo, hi = (np.array(c) for c in meta["bounding_box"])
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    poses, cams = read_gt_poses(out / "gt_poses.csv"), read_cameras(out / "cameras.csv")
    assert set(poses) == set(split.image)
    for name, pose in poses.items():
        cam = cams[name]
        uv, z = project(K(cam.params), pose, corners)
        assert (z > 0).all(), name
        assert (uv[:, 0] > 0).all() and (uv[:, 0] < cam.width).all(), name
        assert (uv[:, 1] > 0).all() and (uv[:, 1] < cam.height).all(), name
    gt = pd.read_csv(out / "gt_poses.csv")
    q = gt[["qw", "qx", "qy", "qz"]].to_numpy()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    assert (q[:, 0] >= 0).all()
