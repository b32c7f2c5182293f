"""Dense step: COLMAP's dense-map format, the CPU stereo backend, COLMAP's fusion and its
visibility file, on a small synthetic scene with an exact (ground-truth) sparse model."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest
from fixtures.mvs_scene import (
    cloud_metrics,
    ground_truth_model,
    mesh_distances,
    read_points,
)

from descloc.mvs import (
    CpuStereoOptions,
    read_array,
    read_fused_visibility,
    read_visibility,
    run_stereo,
    write_array,
)
from descloc.mvs.colmap_io import array_bytes
from descloc.mvs.cpu_stereo import workspace_views
from descloc.mvs.dense import DenseOptions, FusionOptions, reconstruct_dense
from descloc.synthetic.scene import SceneOptions, generate_scene

# 10 train + 2 query views over the whole street corner (3.3 m apart: wide baselines, little
# overlap at the ends), at 480x360 to keep the module near a minute.
SCENE = SceneOptions(
    n_train=10, n_query=2, scanner_points=200_000, width=480, height=360, focal=393.75
)


# --------------------------------------------------------------------------------------------
# colmap_io


def test_array_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    depth = rng.random((7, 5)).astype(np.float32)
    normals = rng.standard_normal((7, 5, 3)).astype(np.float32)
    for a in (depth, normals):
        path = write_array(tmp_path / "sub" / f"a{a.ndim}.bin", a)
        b = read_array(path)
        assert b.dtype == np.float32 and b.shape == a.shape
        np.testing.assert_array_equal(a, b)
    assert not [p for p in (tmp_path / "sub").iterdir() if p.name.startswith(".")]  # no temps
    # float64 input is stored as float32; overwriting replaces the file
    write_array(tmp_path / "sub" / "a2.bin", depth.astype(np.float64) * 2)
    np.testing.assert_array_equal(read_array(tmp_path / "sub" / "a2.bin"), depth * 2)


def test_array_layout_is_colmaps(tmp_path: Path) -> None:
    """Header ``width&height&channels&``, then float32 little-endian, channel planes, rows."""
    h, w, c = 2, 3, 3
    a = np.arange(h * w * c, dtype=np.float32).reshape(h, w, c)
    data = array_bytes(a)
    assert data.startswith(b"3&2&3&")
    body = data[len(b"3&2&3&") :]
    assert len(body) == 4 * h * w * c
    values = struct.unpack(f"<{h * w * c}f", body)
    for ch in range(c):
        for row in range(h):
            for col in range(w):
                assert values[ch * w * h + row * w + col] == a[row, col, ch]
    # a file written byte by byte as COLMAP's Mat<float>::Write does
    depth = [[1.5, -2.0], [0.0, 3.25]]
    raw = b"2&2&1&" + struct.pack("<4f", 1.5, -2.0, 0.0, 3.25)
    (tmp_path / "d.bin").write_bytes(raw)
    np.testing.assert_array_equal(read_array(tmp_path / "d.bin"), np.array(depth, np.float32))
    assert (tmp_path / "d.bin").read_bytes() == array_bytes(np.array(depth))


def test_array_errors(tmp_path: Path) -> None:
    (tmp_path / "short.bin").write_bytes(b"2&2&1&" + struct.pack("<3f", 1, 2, 3))
    with pytest.raises(ValueError, match="holds 3"):
        read_array(tmp_path / "short.bin")
    (tmp_path / "junk.bin").write_bytes(b"PLY\x00\x01")
    with pytest.raises(ValueError):
        read_array(tmp_path / "junk.bin")
    with pytest.raises(ValueError):
        write_array(tmp_path / "x.bin", np.zeros(4))


def test_read_visibility(tmp_path: Path) -> None:
    raw = struct.pack("<Q", 2) + struct.pack("<I", 2) + struct.pack("<2I", 3, 0)
    raw += struct.pack("<I", 1) + struct.pack("<I", 7)
    (tmp_path / "f.ply.vis").write_bytes(raw)
    vis = read_visibility(tmp_path / "f.ply.vis")
    assert [v.tolist() for v in vis] == [[3, 0], [7]]
    (tmp_path / "bad.vis").write_bytes(raw[:-4])
    with pytest.raises(ValueError):
        read_visibility(tmp_path / "bad.vis")


def test_run_stereo_backends(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="backend"):
        run_stereo(tmp_path, CpuStereoOptions(), backend="opencl")  # type: ignore[arg-type]
    if not pycolmap.has_cuda:
        with pytest.raises(ValueError, match="CUDA"):
            run_stereo(tmp_path, CpuStereoOptions(), backend="cuda")


# --------------------------------------------------------------------------------------------
# CPU stereo on the synthetic scene


@pytest.fixture(scope="module")
def dense(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("mvs")
    scene = generate_scene(root / "scene", SCENE)
    # image ids in a random order, so that the fusion's image indices (positions in the
    # workspace model) differ from both the ids and the name order
    ground_truth_model(scene, root / "sparse", num_points=20_000, permute_ids=True)
    # the dense stage itself: undistortion, CPU stereo, fusion, fused.ply.images.txt
    workspace = root / "dense"
    fused = root / "out" / "fused.ply"
    reconstruct_dense(
        model_dir=root / "sparse",
        image_dir=scene / "images",
        train=set(),  # used in strict mode only
        workspace=workspace,
        fused=fused,
        options=DenseOptions(
            backend="cpu",
            max_image_size=SCENE.width,
            fusion=FusionOptions(min_num_pixels=3),  # 12 views only
        ),
    )
    rec = pycolmap.Reconstruction(str(workspace / "sparse"))
    names = [im.name for im in rec.images.values()]
    return {"scene": scene, "workspace": workspace, "names": names, "fused": fused}


def _gt_depth(scene: Path, name: str) -> np.ndarray:
    """Ground-truth depth in COLMAP's MVS pixel convention: pixel (row, col) holds the depth
    along the ray through image point (col, row), half a pixel up-left of the pixel centre the
    synthetic depth is rendered at; inverse depth is interpolated where the four neighbours
    agree (planes: exact), else the nearest is taken."""
    z = cv2.imread(str(scene / "depth" / name.replace(".jpg", ".png")), cv2.IMREAD_UNCHANGED)
    z = z.astype(np.float32) / 1000.0
    inv = np.where(z > 0, 1.0 / np.maximum(z, 1e-6), 0.0).astype(np.float32)
    h, w = z.shape
    mx, my = np.meshgrid(np.arange(w, dtype=np.float32) - 0.5, np.arange(h, dtype=np.float32) - 0.5)
    near = cv2.remap(inv, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    lin = cv2.remap(inv, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inv2 = np.where(np.abs(lin - near) < 0.01 * near, lin, near)
    return np.where(inv2 > 0, 1.0 / np.maximum(inv2, 1e-9), 0.0)


def _gt_normals(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame unit normals (towards the camera) of a depth map in COLMAP's MVS pixel
    convention by central differences; NaN where the neighbourhood is not one smooth surface."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    X = np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], -1)
    du = np.full_like(X, np.nan)
    dv = np.full_like(X, np.nan)
    du[:, 1:-1] = X[:, 2:] - X[:, :-2]
    dv[1:-1] = X[2:] - X[:-2]
    n = np.cross(du, dv)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n *= -np.sign((n * X).sum(-1, keepdims=True))
    smooth = np.zeros((h, w), bool)
    smooth[2:-2, 2:-2] = True
    for dy in (-2, 0, 2):
        for dx in (-2, 0, 2):
            shifted = np.roll(depth, (dy, dx), axis=(0, 1))
            smooth &= np.abs(shifted - depth) < 0.03 * depth
    n[~smooth] = np.nan
    return n


def test_stereo_writes_every_map(dense: dict) -> None:
    ws = dense["workspace"]
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    expected = {rec.image(i).name for i in rec.reg_image_ids()}
    assert set(dense["names"]) == expected
    for name in expected:
        cam = rec.camera(rec.find_image_with_name(name).camera_id)
        for kind in ("photometric", "geometric"):
            d = read_array(ws / "stereo" / "depth_maps" / f"{name}.{kind}.bin")
            n = read_array(ws / "stereo" / "normal_maps" / f"{name}.{kind}.bin")
            assert d.shape == (cam.height, cam.width)
            assert n.shape == (cam.height, cam.width, 3)
            assert np.all(np.isfinite(d)) and np.all(d >= 0)


def test_depth_maps_match_ground_truth(dense: dict) -> None:
    """Geometric maps: median relative error below 0.3% (2.4 cm at the facades' 8 m; a 0.1
    pixel matching error at these baselines is 0.05-0.2%, a map of wrong matches is > 1%),
    under 2% of pixels off by more than 5%, and a third of the pixels with ground truth
    covered on average (the views at the ends of the path share little)."""
    scene, ws = dense["scene"], dense["workspace"]
    fractions, medians, gross = [], [], []
    for name in dense["names"]:
        gt = _gt_depth(scene, name)
        d = read_array(ws / "stereo" / "depth_maps" / f"{name}.geometric.bin")
        both = (d > 0) & (gt > 0)
        assert ((d > 0) & (gt == 0)).mean() < 0.01  # hardly anything on the sky
        if both.sum() < 100:
            fractions.append(0.0)
            continue
        rel = np.abs(d[both] - gt[both]) / gt[both]
        fractions.append(both.sum() / (gt > 0).sum())
        medians.append(np.median(rel))
        gross.append(np.mean(rel > 0.05))
    assert np.mean(fractions) >= 0.33, fractions
    assert np.median(medians) < 0.003, medians
    assert np.max(medians) < 0.006, medians
    assert np.mean(gross) < 0.02, gross


def test_normals_point_towards_the_camera(dense: dict) -> None:
    ws = dense["workspace"]
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    angles = []
    for view in workspace_views(rec):
        d = read_array(ws / "stereo" / "depth_maps" / f"{view.name}.geometric.bin")
        n = read_array(ws / "stereo" / "normal_maps" / f"{view.name}.geometric.bin")
        valid = d > 0
        assert np.all(n[~valid] == 0)
        nv = n[valid]
        np.testing.assert_allclose(np.linalg.norm(nv, axis=1), 1.0, atol=1e-4)
        h, w = d.shape
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        Kinv = np.linalg.inv(view.K)
        rays = np.stack(
            [Kinv[0, 0] * u + Kinv[0, 2], Kinv[1, 1] * v + Kinv[1, 2], np.ones_like(d)], -1
        )[valid]
        assert np.all((nv * rays).sum(1) < 0)  # towards the camera
        gt = _gt_normals(_gt_depth(dense["scene"], view.name), view.K)[valid]
        ok = np.isfinite(gt).all(1)
        cos = np.clip((gt[ok] * nv[ok]).sum(1), -1, 1)
        angles.append(np.degrees(np.arccos(cos)))
    angles = np.concatenate(angles)
    # fusion merges pixels whose normals agree within 10 degrees by default
    assert np.median(angles) < 6.0
    assert np.mean(angles < 15.0) > 0.8


def test_fused_cloud_is_accurate(dense: dict) -> None:
    """Median distance to the scanner cloud near its own sampling limit (200k points on
    ~1500 m2: nearest-neighbour spacing about 4 cm) and to the true surfaces below 1 cm."""
    scene, fused = dense["scene"], dense["fused"]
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


def test_fused_visibility_names_images_that_see_the_point(dense: dict) -> None:
    """The files the dense stage writes (fused.ply.vis and fused.ply.images.txt) read by the
    map stage's reader name the images that see each point: the .vis indices are positions
    in the workspace model's registered images (as read from disk: by image id), which the
    fixture makes differ from the name order."""
    ws, fused = dense["workspace"], dense["fused"]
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


def test_fusion_reconstruction_has_no_tracks(dense: dict, tmp_path: Path) -> None:
    """pycolmap.stereo_fusion's returned model holds the fused points without tracks: the
    .vis file is the only record of which images made a point."""
    options = pycolmap.StereoFusionOptions()
    options.min_num_pixels = 3
    rec = pycolmap.stereo_fusion(
        output_path=str(tmp_path / "f.ply"),
        workspace_path=str(dense["workspace"]),
        input_type="geometric",
        options=options,
        output_type="PLY",
    )
    assert rec.num_points3D() > 0
    assert all(p.track.length() == 0 for p in rec.points3D.values())
