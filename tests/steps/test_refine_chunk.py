"""Rule refine_chunk: a Descriptor-Matcher chunk's poses refined against a known map, from the
stage's files: a pose a few centimetres off comes back near the truth, a pose metres wrong is
rejected by the render check with its reason, an unregistered query stays unregistered with
the Descriptor-Matcher's reason, and every row's seconds adds the refinement's time."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from descloc.errors import InputError
from descloc.localization import methods
from descloc.localization.results import (
    QueryResult,
    read_inliers,
    write_features,
    write_results,
)
from descloc.sfm.sift import SiftExtractor, SiftOptions
from descloc.utils.geometry import Pose


@pytest.mark.slow
def test_refine_chunk_refines_rejects_and_passes_failures_on(
    scan_scene: Path, scan_index: Path, tmp_path: Path
) -> None:
    from descloc.data import records_in
    from descloc.datasets import get_reader
    from descloc.pointcloud.filters import median_spacing
    from descloc.pointcloud.formats import read_point_cloud
    from descloc.steps import refine_chunk

    root = scan_scene
    cloud = read_point_cloud(root / "scanner.ply")
    spacing = median_spacing(cloud.points)
    (tmp_path / "map.json").write_text(json.dumps({"median_spacing": spacing}))
    records = records_in(get_reader("synthetic")(root).images, "query")
    assert len(records) == 3
    images = tmp_path / "images"
    images.mkdir()
    for rec in records:
        (images / rec.name).parent.mkdir(parents=True, exist_ok=True)
        (images / rec.name).symlink_to(rec.source)
    pd.DataFrame(
        [
            {"image": r.name, "model": r.camera.model, "width": r.camera.width,
             "height": r.camera.height, "params": " ".join(map(str, r.camera.params))}
            for r in records
        ]
    ).to_csv(tmp_path / "cameras.csv", index=False)  # fmt: skip
    (tmp_path / "dataset.json").write_text(
        json.dumps({"name": "x", "units": "m", "files": {"cameras": True}})
    )
    near, far, failed = records
    turn = Rotation.from_rotvec(np.radians([0.6, -0.5, 0.4])).as_matrix()
    start = Pose.from_center(turn @ near.cam_from_world.R, near.cam_from_world.center + 0.03)
    wrong = Pose.from_center(far.cam_from_world.R, far.cam_from_world.center + [2.0, 0.0, 1.0])
    sift = SiftExtractor(SiftOptions(max_image_size=3200, max_num_features=8192, num_threads=2))
    located = [
        QueryResult(near.name, True, start.R, start.t, 40, 1000, seconds=1.5),
        QueryResult(far.name, True, wrong.R, wrong.t, 40, 1000, seconds=2.5),
        QueryResult(failed.name, False, seconds=3.5, reason="too few inliers"),
    ]
    for r, rec in zip(located, records, strict=True):  # the photos' SIFT, as localize_chunk's
        r.features = sift.extract(sift.read(rec.source))
    write_results(tmp_path / "dm.csv", located)
    write_features(tmp_path / "dm.features.npz", located)
    options = {
        "dataset": "x",
        "method": methods.REFINED,
        "chunk": 0,
        "seed": 0,
        "refine": {"max_rounds": 1},  # points: sfm, the default
    }
    job = dict(
        located=tmp_path / "dm.csv",
        located_features=tmp_path / "dm.features.npz",
        split=tmp_path / "split.csv",  # not read: the chunk's queries are located's
        map=root / "scanner.ply",
        map_report=tmp_path / "map.json",
        index=scan_index,
        cameras=tmp_path / "cameras.csv",
        meta=tmp_path / "dataset.json",
        images=images,
        model=tmp_path / "no_model",  # not read: the dataset has intrinsics
        chunk=tmp_path / "chunk.csv",
        inliers=tmp_path / "chunk.inliers.npz",
    )
    results = refine_chunk.main(options, **job)
    by_name = {r.image: r for r in results}
    refined = by_name[near.name]
    assert refined.registered, refined.reason
    before = np.linalg.norm(start.center - near.cam_from_world.center)
    after = np.linalg.norm(Pose(refined.R, refined.t).center - near.cam_from_world.center)
    assert after < 0.25 * spacing < before, (before, after, spacing)
    assert refined.seconds > 1.5 and refined.inliers >= 50
    assert not by_name[far.name].registered
    assert by_name[far.name].reason.startswith("render check"), by_name[far.name].reason
    assert by_name[far.name].seconds > 2.5
    assert not by_name[failed.name].registered
    assert by_name[failed.name].reason == "descriptor_matcher: too few inliers"
    assert by_name[failed.name].seconds == 3.5
    chunk = pd.read_csv(tmp_path / "chunk.csv", dtype={"image": str})
    assert chunk.image.tolist() == [near.name, far.name, failed.name]
    assert chunk.registered.tolist() == [True, False, False]
    assert {"seconds_render", "seconds_sift", "seconds_match", "seconds_pose"} <= set(chunk)
    (points2D, points3D), *rest = read_inliers([tmp_path / "chunk.inliers.npz"]).values()
    assert not rest and len(points2D) == refined.inliers
    # the inliers are the refined pose's: their map points project onto their keypoints
    cam = near.camera.to_pycolmap()
    uv = np.asarray(cam.img_from_cam(points3D @ refined.R.T + refined.t))
    assert np.median(np.linalg.norm(uv - points2D, axis=1)) < 2.0
    # the SIFT of another run, without a query this chunk registered: one line naming both
    # files, and no chunk written
    write_features(tmp_path / "other.features.npz", located[1:])
    with pytest.raises(InputError, match=r"other\.features\.npz: no SIFT of query .*dm\.csv"):
        refine_chunk.main(options, **{**job, "located_features": tmp_path / "other.features.npz",
                                      "chunk": tmp_path / "c2.csv"})  # fmt: skip
    assert not (tmp_path / "c2.csv").exists()


def test_a_map_without_colours_is_one_clear_error(tmp_path: Path) -> None:
    """A laser scan without colours cannot be rendered: the step names the file and the
    switch that leaves the refinement out, before reading anything else."""
    from descloc.pointcloud.formats import PointCloud, write_ply
    from descloc.steps import refine_chunk

    write_ply(tmp_path / "map.ply", PointCloud(np.random.default_rng(0).normal(size=(50, 3))))
    write_results(tmp_path / "dm.csv", [QueryResult("q.png", False, reason="x")])
    write_features(tmp_path / "dm.features.npz", [])
    with pytest.raises(InputError, match=r"map\.ply: the map has no colours.*enabled: false"):
        refine_chunk.main(
            {"dataset": "x", "method": methods.REFINED, "chunk": 0, "seed": 0, "refine": {}},
            located=tmp_path / "dm.csv", located_features=tmp_path / "dm.features.npz",
            split=tmp_path / "none.csv", map=tmp_path / "map.ply",
            map_report=tmp_path / "none.json", cameras=tmp_path / "none.csv",
            meta=tmp_path / "none.json", images=tmp_path, model=tmp_path,
            chunk=tmp_path / "chunk.csv", inliers=tmp_path / "chunk.npz",
        )  # fmt: skip
    assert not (tmp_path / "chunk.csv").exists()
