"""Step ``align_scan`` in survey coordinates: the registration runs in the ingested scan's
local frame, ``alignment.json`` reports the similarity into the scan's own frame (the frame
offset added), and ``align.scan_initial`` is read in that frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.corner_cloud import corner_cloud
from fixtures.options import step_options
from scipy.spatial.transform import Rotation

from descloc.pointcloud.formats import PointCloud, read_point_cloud, write_ply
from descloc.steps import align_scan
from descloc.utils.io import write_model

pytestmark = pytest.mark.slow  # open3d's registration (ICP from scan_initial): seconds

OFFSET = np.array([512_300.0, 5_401_200.0, 0.0])
SCALE, ROT = 1.7, Rotation.from_euler("zyx", [40, 5, -3], degrees=True).as_matrix()
SHIFT = np.array([2.0, -1.0, 0.5])  # scan = SCALE ROT model + SHIFT, in the local frame


def _inputs(tmp: Path, offset: np.ndarray) -> dict[str, Path]:
    scan = corner_cloud(20_000, seed=0)
    model = (corner_cloud(15_000, seed=1) - SHIFT) @ ROT / SCALE  # its inverse
    write_ply(tmp / "scanner.ply", PointCloud(scan))
    write_ply(tmp / "fused.ply", PointCloud(model))
    meta = {"name": "site", "files": {"scanner": True, "gt_poses": False, "cameras": False},
            "frame_offset": offset.tolist()}  # fmt: skip
    (tmp / "dataset.json").write_text(json.dumps(meta))
    rec = pycolmap.Reconstruction()
    rec.add_camera(pycolmap.Camera(model="SIMPLE_PINHOLE", width=64, height=48,
                                   params=[50, 32, 24], camera_id=1))  # fmt: skip
    write_model(rec, tmp / "model")
    return {
        "model": tmp / "model", "fused": tmp / "fused.ply", "scanner": tmp / "scanner.ply",
        "meta": tmp / "dataset.json", "aligned_model": tmp / "out" / "model",
        "aligned_fused": tmp / "out" / "fused.ply", "alignment": tmp / "alignment.json",
    }  # fmt: skip


def test_alignment_is_reported_in_the_scans_own_frame(tmp_path: Path) -> None:
    """The same local inputs with frame offset 0 and at easting/northing 5e5/5.4e6: the same
    aligned cloud (the local frame), and alignment.json's translation differing by exactly
    the offset; scan_initial (the start: the search would take a minute here) is given in
    the scan's own frame (before: the report was in the local frame, frame_offset was
    nowhere, and a start in the scan's frame was read as local)."""
    reports, clouds = [], []
    for offset in (np.zeros(3), OFFSET):
        d = tmp_path / ("far" if offset.any() else "near")
        d.mkdir()
        q = Rotation.from_matrix(ROT).as_quat()  # x, y, z, w
        start = {"scale": SCALE, "rotation_wxyz": [q[3], *q[:3]],
                 "translation": (SHIFT + offset).tolist()}  # fmt: skip
        options = step_options("site", align={"scan_initial": start})
        reports.append(align_scan.main(options, **_inputs(d, offset)))
        clouds.append(read_point_cloud(d / "out" / "fused.ply").points)
        saved = json.loads((d / "alignment.json").read_text())
        assert saved["frame_offset"] == offset.tolist()
    near, far = reports
    assert near["scale"] == pytest.approx(SCALE, rel=2e-3)
    assert far["scale"] == pytest.approx(near["scale"], rel=1e-9)
    np.testing.assert_allclose(near["translation"], SHIFT, atol=0.02)
    np.testing.assert_allclose(np.subtract(far["translation"], near["translation"]), OFFSET,
                               rtol=0, atol=1e-6)  # fmt: skip
    np.testing.assert_allclose(clouds[0], clouds[1], rtol=0, atol=1e-6)
