"""The 3D feature stage (keypoints + RIFT on a map, lengths relative to the spacing) and the 2D
features (COLMAP SIFT from the sparse stage's one extractor configuration)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fixtures.feature_clouds import textured_corner
from fixtures.options import step_options

from descloc.features3d.features import (
    Features3DOptions,
    compute_features3d,
    features3d_options,
    read_features3d,
)
from descloc.features3d.neighbours import kdtree_workers, workers
from descloc.pointcloud.filters import median_spacing
from descloc.pointcloud.formats import PointCloud, write_ply
from descloc.steps import features3d


@pytest.fixture(scope="module")
def corner() -> PointCloud:
    return textured_corner()


@pytest.mark.slow
def test_lengths_follow_the_spacing_and_descriptors_are_scale_free(corner: PointCloud) -> None:
    opts = Features3DOptions(units="spacing", sift_min_contrast=0.002)
    a = compute_features3d(corner, opts)
    big = PointCloud(corner.points * 10.0, corner.colors)
    b = compute_features3d(big, opts)
    h = median_spacing(corner.points)
    assert a.meta["spacing"] == pytest.approx(h)
    assert a.meta["lengths"]["rift_radius"] == pytest.approx(8 * h)
    assert len(a) > 20 and a.descriptors.shape == (len(a), 32)
    np.testing.assert_allclose(np.linalg.norm(a.descriptors, axis=1), 1.0, atol=1e-5)
    # scaling the scene by 10 scales h, hence every length: same keypoints, x10
    assert len(b) == len(a)
    np.testing.assert_allclose(b.points3D, a.points3D * 10, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(b.scales, a.scales * 10, rtol=1e-4)
    # descriptors agree except where a neighbour's gradient is numerically degenerate (a
    # near-collinear 3h neighbourhood at the cloud's border; measured: 4 of 96 differ)
    agree = np.abs(b.descriptors - a.descriptors).max(axis=1) < 1e-3
    assert agree.mean() >= 0.9, agree.mean()
    assert len(np.unique(a.points3D, axis=0)) == len(a)  # repeated levels are merged


@pytest.mark.slow
def test_absolute_units_and_a_smaller_scale_give_more_keypoints(corner: PointCloud) -> None:
    h = median_spacing(corner.points)
    rel = compute_features3d(corner, Features3DOptions(units="spacing", sift_min_scale=2.0))
    absolute = compute_features3d(
        corner,
        Features3DOptions(
            units="absolute",
            sift_min_scale=2.0 * h,
            gradient_radius=3.0 * h,
            rift_radius=8.0 * h,
            harris_radius=4.0 * h,
        ),
    )
    np.testing.assert_array_equal(absolute.points3D, rel.points3D)
    finer = compute_features3d(corner, Features3DOptions(units="spacing", sift_min_scale=1.0))
    assert len(finer) > len(rel)


def test_stage_writes_npz_and_report_and_reads_back(corner: PointCloud, tmp_path: Path) -> None:
    map_path = write_ply(tmp_path / "map.ply", corner)
    out = tmp_path / "features3d" / "sift3d_rift.npz"
    # lengths in h: the SfM model and split are not read (the footprint's: test_footprint.py)
    options = step_options(features3d={"units": "spacing"}, detector="sift3d", descriptor="rift")
    report = features3d.main(options, map=map_path, model=tmp_path / "no_model",
                             split=tmp_path / "no_split.csv", features=out,
                             report=out.with_suffix(".json"))  # fmt: skip
    assert report["unit"] == report["spacing"] and report["footprint"] is None
    back = read_features3d(out)
    assert report["keypoints"] == len(back) > 0
    assert back.points3D.dtype == np.float32 and back.descriptors.shape == (len(back), 32)
    saved = json.loads(out.with_suffix(".json").read_text())
    assert saved["options"]["detector"] == "sift3d" and saved["keypoints"] == len(back)
    # points far outside the map's bounding box would mean a unit mix-up
    assert (back.points3D.min(axis=0) >= corner.points.min(axis=0) - 1e-3).all()
    assert (back.points3D.max(axis=0) <= corner.points.max(axis=0) + 1e-3).all()


@pytest.mark.slow
def test_the_steps_threads_split_kdtree_queries_without_changing_a_bit(
    corner: PointCloud, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Rule features3d's threads go to scipy's KD-tree queries (neighbours.kdtree_workers);
    the keypoints and descriptors are those of one thread, bit for bit."""
    map_path = write_ply(tmp_path / "map.ply", corner)
    options = step_options(features3d={"units": "spacing"}, detector="sift3d", descriptor="rift")
    seen: list[int] = []
    compute = features3d.compute_features3d

    def recording(*args, **kwargs):
        seen.append(workers())
        return compute(*args, **kwargs)

    monkeypatch.setattr(features3d, "compute_features3d", recording)
    outs = []
    for threads in (1, 2):
        out = tmp_path / f"t{threads}" / "sift3d_rift.npz"
        features3d.main(options, map=map_path, model=tmp_path / "no_model",
                        split=tmp_path / "no_split.csv", features=out,
                        report=out.with_suffix(".json"), threads=threads)  # fmt: skip
        outs.append(read_features3d(out))
    assert seen == [1, 2] and len(outs[0]) > 0
    assert np.array_equal(outs[0].points3D, outs[1].points3D)
    assert np.array_equal(outs[0].descriptors, outs[1].descriptors)
    assert workers() == 1  # the setting ends with the step
    with kdtree_workers(3):
        assert workers() == 3
    with pytest.raises(ValueError, match="n must be >= 1"), kdtree_workers(0):
        pass


def test_harris_detector_runs_through_the_stage(corner: PointCloud) -> None:
    f = compute_features3d(corner, Features3DOptions(units="spacing", detector="harris3d"))
    assert f.meta["options"]["detector"] == "harris3d"
    assert f.descriptors.shape == (len(f), 32)
    # the corner's edges are where normals vary: keypoints lie near x=0, y=0 or z=0 edges
    assert len(f) > 0  # measured: 64 on this corner
    near_edge = (np.sort(np.abs(f.points3D), axis=1)[:, 1] < 0.2).mean()
    assert near_edge > 0.8


def test_bad_options_and_inputs_are_named() -> None:
    with pytest.raises(ValueError, match="Unknown 3D detector"):
        Features3DOptions(detector="iss")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rift_radius"):
        Features3DOptions(rift_radius=0)
    with pytest.raises(ValueError, match="footprint_factor"):
        Features3DOptions(footprint_factor=0)
    with pytest.raises(ValueError, match="needs the SIFT pixel footprint"):
        compute_features3d(textured_corner(), Features3DOptions(units="footprint"))  # not given
    with pytest.raises(ValueError, match="coloured"):
        compute_features3d(PointCloud(np.zeros((10, 3))), Features3DOptions())
    with pytest.raises(FileNotFoundError, match="nothere.npz"):
        read_features3d(Path("nothere.npz"))


def test_options_from_config_params() -> None:
    from descloc.config import load_config

    cfg = load_config(
        {"datasets": {"synthetic": {"format": "synthetic", "source": {"generate": True}}}},
        base_dir=Path(__file__).resolve().parents[2],
    )
    opts = features3d_options(cfg.params("synthetic"), detector="sift3d", descriptor="rift")
    assert opts == Features3DOptions()  # the schema's defaults are the dataclass's
