"""The SIFT pixel footprint (descloc.features3d.footprint) and the 3D features' lengths in its
unit: photos at known, non-identity poses see sparse points at known depths; the footprint is
their median depth over the focal length of the image SIFT saw, and the features3d step's
lengths are multiples of footprint_factor times it, not of the map's spacing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.feature_clouds import textured_corner
from fixtures.options import step_options

from descloc.features3d.footprint import footprint, sift_scale
from descloc.pointcloud.filters import median_spacing
from descloc.pointcloud.formats import write_ply
from descloc.steps import features3d
from descloc.utils.geometry import rotmat_from_quat


def _model(out: Path | None, depths: dict[str, list[float]], *, width: int = 2400,
           focal: float = 1000.0) -> pycolmap.Reconstruction:  # fmt: skip
    """One photo per name, turned and moved (not the identity), each seeing points at the
    given depths along rays off its optical axis."""
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, "SIMPLE_PINHOLE", focal, width, width * 2 // 3)
    rec.add_camera_with_trivial_rig(cam)
    rng = np.random.default_rng(1)
    for k, (name, ds) in enumerate(depths.items(), start=1):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R, t = rotmat_from_quat(q), rng.normal(size=3) * 5
        image = pycolmap.Image(name=name, camera_id=1, image_id=k)
        image.points2D = pycolmap.Point2DList(
            [pycolmap.Point2D(np.array([100.0 + i, 50.0])) for i in range(len(ds))]
        )
        rot = pycolmap.Rotation3d(np.array([q[1], q[2], q[3], q[0]]))
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rot, t))
        for i, d in enumerate(ds):
            ray = np.array([0.1 * i, -0.05, 1.0])
            X = R.T @ (ray / ray[2] * d - t)  # world point at depth d in this photo
            track = pycolmap.Track()
            track.add_element(k, i)
            rec.add_point3D(X, track, np.zeros(3, np.uint8))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        rec.write_binary(str(out))
    return rec


def test_the_footprint_is_the_median_depth_over_the_sift_images_focal_length() -> None:
    rec = _model(None, {"a.jpg": [4.0, 6.0, 100.0], "b.jpg": [5.0, 7.0], "q.jpg": [1e3] * 9})
    # SIFT sees the 2400 px photos at 1200 px: focal 1000 -> 500 px; q.jpg is not a train photo
    value, report = footprint(rec, {"a.jpg", "b.jpg"}, max_image_size=1200)
    assert value == pytest.approx(6.0 / 500.0)
    assert report["observations"] == 5 and report["photos"] == 2
    same, _ = footprint(rec, {"a.jpg", "b.jpg"}, max_image_size=4000)  # not enlarged
    assert same == pytest.approx(6.0 / 1000.0)
    assert sift_scale(2400, 1600, 1200) == 0.5 and sift_scale(640, 480, 1200) == 1.0
    with pytest.raises(ValueError, match="no train photo"):
        footprint(rec, {"nothere.jpg"}, max_image_size=1200)


def test_the_steps_lengths_follow_the_footprint_not_the_maps_spacing(tmp_path: Path) -> None:
    """units footprint: u = footprint_factor x footprint; the same map gives
    twice the lengths where the photos saw it from twice as far, whatever its spacing."""
    corner = textured_corner()
    map_path = write_ply(tmp_path / "map.ply", corner)
    split = tmp_path / "split.csv"
    split.write_text("image,split\na.jpg,train\nb.jpg,train\n")
    units = []
    for far in (1.0, 2.0):
        model = tmp_path / f"model{far:g}"
        _model(model, {"a.jpg": [2.0 * far, 3.0 * far], "b.jpg": [2.5 * far]})
        out = tmp_path / f"f{far:g}" / "sift3d_rift.npz"
        report = features3d.main(
            step_options(features3d={"units": "footprint"}, detector="sift3d", descriptor="rift"),
            map=map_path, model=model, split=split, features=out,
            report=out.with_suffix(".json"),
        )  # fmt: skip
        saved = json.loads(out.with_suffix(".json").read_text())
        want = 1.4 * 2.5 * far / 500.0  # median depth 2.5 far, 1000 px focal at half size
        # the model's binary file keeps its poses' rotations to about 1e-6
        assert saved["unit"] == pytest.approx(want, rel=1e-5)
        assert report["footprint"] == pytest.approx(want / 1.4, rel=1e-5)
        assert saved["lengths"]["rift_radius"] == pytest.approx(8 * want, rel=1e-5)
        assert saved["spacing"] == pytest.approx(
            median_spacing(corner.points), rel=1e-5
        )  # PLY: float32
        units.append(saved["unit"])
    assert units[1] == pytest.approx(2 * units[0], rel=1e-5)
