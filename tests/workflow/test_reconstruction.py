"""The reconstruction chain end to end on a reduced synthetic scene: SfM, alignment into the
metric ground-truth frame, CPU multi-view stereo, COLMAP fusion, query-only point removal,
SOR; the map is compared with the scene's laser-scanner cloud."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fixtures.mvs_scene import cloud_metrics, mesh_distances, visible_scanner_mask

from descloc.data import images_in, read_split
from descloc.mvs.dense import DenseOptions, reconstruct_dense
from descloc.pointcloud.formats import read_point_cloud
from descloc.pointcloud.map_cloud import MapOptions, build_map

pytestmark = pytest.mark.slow


def test_map_matches_the_scanner_cloud(
    small_synthetic: Path, small_sparse: Path, tmp_path: Path
) -> None:
    report = json.loads((small_sparse / "alignment.json").read_text())
    assert report["registered"] == report["images"] == 28
    scene_size = 40.0  # metres, the diagonal of the 32 m x 22 m corner
    assert report["train"]["position_median"] < 0.005 * scene_size

    split = read_split(small_synthetic / "split.csv")
    train = set(images_in(split, "train"))
    mvs = reconstruct_dense(
        model_dir=small_sparse / "model",
        image_dir=small_synthetic / "images",
        train=train,
        workspace=tmp_path / "dense" / "workspace",
        fused=tmp_path / "dense" / "fused.ply",
        options=DenseOptions(backend="cpu"),
    )
    assert mvs["backend"] == "cpu" and mvs["fused_points"] > 10_000
    built = build_map(
        cloud_path=tmp_path / "dense" / "fused.ply",
        vis_path=tmp_path / "dense" / "fused.ply.vis",
        images_path=tmp_path / "dense" / "fused.ply.images.txt",
        out=tmp_path / "dense" / "map.ply",
        options=MapOptions(),
        train=train,
    )
    assert built["points"] == len(read_point_cloud(tmp_path / "dense" / "map.ply"))
    json.dumps(built)  # the report is plain JSON

    scene = small_synthetic.parent / "scene"
    scanner = read_point_cloud(scene / "scanner.ply").points
    dense = read_point_cloud(tmp_path / "dense" / "map.ply").points
    visible = visible_scanner_mask(scene, sorted(train), scanner)
    metrics = cloud_metrics(dense, scanner, radius=0.10, reference_mask=visible)
    to_mesh = float(np.median(mesh_distances(dense, scene / "mesh.ply")))
    print(
        f"reduced synthetic scene: {report['registered']}/28 registered, {metrics}, "
        f"median distance to the mesh {to_mesh:.4f} m"
    )
    # the bounds for the default scene are 5 cm and 60 %; this reduced scene has a
    # third of the train images (measured: 47.5 % coverage), and its 200k-point scanner cloud
    # is ~4 cm apart, so the distance to the true mesh is the sharper accuracy check
    assert metrics.median_distance <= 0.05, metrics
    assert to_mesh <= 0.02
    assert metrics.coverage >= 0.40, metrics
