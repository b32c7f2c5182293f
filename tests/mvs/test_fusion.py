"""COLMAP's fusion and its visibility file: the reader on hand-written bytes, and the cloud fused
from the CPU stereo's maps of a small synthetic scene (accurate; its visibility file names the
images that see each point; the fusion's own model has no tracks)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from fixtures.mvs_scene import (
    cloud_metrics,
    distances_to,
    mesh_distances,
    read_points,
)

from descloc.mvs.colmap_io import read_array
from descloc.mvs.fusion import read_fused_visibility, read_visibility
from descloc.mvs.views import workspace_views


def test_read_visibility(tmp_path: Path) -> None:
    raw = struct.pack("<Q", 2) + struct.pack("<I", 2) + struct.pack("<2I", 3, 0)
    raw += struct.pack("<I", 1) + struct.pack("<I", 7)
    (tmp_path / "f.ply.vis").write_bytes(raw)
    vis = read_visibility(tmp_path / "f.ply.vis")
    assert [v.tolist() for v in vis] == [[3, 0], [7]]
    (tmp_path / "bad.vis").write_bytes(raw[:-4])
    with pytest.raises(ValueError):
        read_visibility(tmp_path / "bad.vis")


def test_distances_to_hand_computed() -> None:
    """The nearest-neighbour distances the accuracy check below measures with."""
    reference = np.array([[0.0, 0, 0], [10, 0, 0]])
    points = np.array([[3.0, 4, 0], [10, 0, 2], [6, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(distances_to(points, reference), [5.0, 2.0, 4.0, 0.0])
    assert distances_to(np.empty((0, 3)), reference).shape == (0,)
    with pytest.raises(ValueError, match="empty"):
        distances_to(points, np.empty((0, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        distances_to(np.zeros((2, 6)), reference)


def test_fused_cloud_is_accurate(street_mvs: dict) -> None:
    """Median distance to the scanner cloud near its own sampling limit (200k points on
    ~1500 m2: nearest-neighbour spacing about 4 cm) and to the true surfaces below 1 cm."""
    scene, fused = street_mvs["scene"], street_mvs["fused"]
    assert Path(f"{fused}.vis").is_file()
    points = read_points(fused)
    assert len(points) > 20_000
    m = cloud_metrics(points, read_points(scene / "scanner.ply"))
    assert m.median_distance < 0.06, m
    d = mesh_distances(points, scene / "mesh.ply")
    assert np.median(d) < 0.01
    assert np.percentile(d, 90) < 0.05


def _agreement(point: np.ndarray, view, depth: np.ndarray) -> tuple[bool, bool]:
    """(in view: in front and within fusion's 2 px reprojection tolerance of the image, as a
    fused point is the median of its pixels' points; depth agrees: the image's depth map holds
    the point within 2% near its projection)."""
    x = view.R @ point + view.t
    if x[2] <= 0:
        return False, False
    u = view.K[0, 0] * x[0] / x[2] + view.K[0, 2]
    v = view.K[1, 1] * x[1] / x[2] + view.K[1, 2]
    if not (-3 <= u <= view.width + 2 and -3 <= v <= view.height + 2):
        return False, False
    c, r = int(round(u)), int(round(v))
    patch = depth[max(r - 2, 0) : max(r + 3, 0), max(c - 2, 0) : max(c + 3, 0)]
    return True, bool(np.any(np.abs(patch - x[2]) < 0.02 * x[2]))


def test_fused_visibility_names_images_that_see_the_point(street_mvs: dict) -> None:
    """The files the dense stage writes (fused.ply.vis and fused.ply.images.txt) read by the
    map stage's reader name the images that see each point: the .vis indices are positions
    in the workspace model's registered images (as read from disk: by image id), which the
    fixture makes differ from the name order."""
    ws, fused = street_mvs["workspace"], street_mvs["fused"]
    vis = read_fused_visibility(Path(f"{fused}.vis"), Path(f"{fused}.images.txt"))
    points = read_points(fused)
    assert len(vis) == len(points)
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    views = {v.name: v for v in workspace_views(rec)}
    assert all(1 <= len(v) <= len(views) and set(v) <= set(views) for v in vis)
    depths = {
        name: read_array(ws / "stereo" / "depth_maps" / f"{name}.geometric.bin") for name in views
    }
    order = [rec.image(i).name for i in rec.reg_image_ids()]
    by_name = sorted(views)
    assert order != by_name  # the check below can tell the two orders apart
    wrong = {a: b for a, b in zip(order, by_name, strict=True)}  # names mapped by name order
    rng = np.random.default_rng(0)
    sample = rng.choice(len(points), 2000, replace=False)
    seen = agree = wrong_agree = total = 0
    for i in sample:
        for name in vis[i]:
            s, a = _agreement(points[i], views[name], depths[name])
            seen += s
            agree += a
            wrong_agree += _agreement(points[i], views[wrong[name]], depths[wrong[name]])[1]
            total += 1
    assert seen == total
    assert agree >= 0.98 * total
    assert wrong_agree < 0.8 * total


def test_fusion_reconstruction_has_no_tracks(street_mvs: dict, tmp_path: Path) -> None:
    """pycolmap.stereo_fusion's returned model holds the fused points without tracks: the
    .vis file is the only record of which images made a point."""
    options = pycolmap.StereoFusionOptions()
    options.min_num_pixels = 3
    rec = pycolmap.stereo_fusion(
        output_path=str(tmp_path / "f.ply"),
        workspace_path=str(street_mvs["workspace"]),
        input_type="geometric",
        options=options,
        output_type="PLY",
    )
    assert rec.num_points3D() > 0
    assert all(p.track.length() == 0 for p in rec.points3D.values())
