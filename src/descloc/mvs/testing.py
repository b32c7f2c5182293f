"""Helpers to develop and check the dense step on the synthetic scene without SfM.

:func:`ground_truth_model` builds a COLMAP sparse model from the scene's exact cameras and
poses, with 3D points sampled on ``scanner.ply`` and tracks in the images where a point
projects and agrees with the ground-truth depth. :func:`visible_scanner_mask` and
:func:`cloud_metrics` measure a dense cloud against ``scanner.ply``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pycolmap
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from descloc.datasets.base import ImageRecord
from descloc.datasets.synthetic_scene import read as read_synthetic

logger = logging.getLogger(__name__)


def read_points(path: Path) -> NDArray[np.float64]:
    """The xyz of a point cloud file (PLY etc.) as (N, 3) float64."""
    pc = o3d.t.io.read_point_cloud(str(path))
    if "positions" not in pc.point:
        return np.zeros((0, 3))
    return pc.point.positions.numpy().astype(np.float64)


def _depth_m(record: ImageRecord, scale: float) -> NDArray[np.float32]:
    if record.depth is None:
        raise FileNotFoundError(f"No ground-truth depth for {record.name}")
    raw = cv2.imread(str(record.depth), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise OSError(f"Could not read {record.depth}")
    return raw.astype(np.float32) * np.float32(scale)


def _observations(
    record: ImageRecord,
    depth: NDArray[np.float32],
    X: NDArray[np.float64],
    max_rel_depth_error: float,
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Indices of the points of X that ``record`` sees (inside, in front, agreeing with the
    ground-truth depth) and their pixel positions (COLMAP convention)."""
    cam = record.camera
    fx, fy, cx, cy = cam.params[:4]
    Xc = record.cam_from_world.transform(X)
    z = Xc[:, 2]
    front = z > 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        u = fx * Xc[:, 0] / z + cx
        v = fy * Xc[:, 1] / z + cy
    inside = front & (u >= 0) & (v >= 0) & (u < cam.width) & (v < cam.height)
    idx = np.flatnonzero(inside)
    col = np.minimum(u[idx].astype(np.intp), cam.width - 1)
    row = np.minimum(v[idx].astype(np.intp), cam.height - 1)
    d = depth[row, col]
    ok = (d > 0) & (np.abs(d - z[idx]) <= max_rel_depth_error * z[idx])
    return idx[ok], np.stack([u[idx[ok]], v[idx[ok]]], axis=1)


def add_tracks(
    rec: pycolmap.Reconstruction,
    X: np.ndarray,
    tracks: list[list[tuple[int, int]]],
    *,
    min_track_length: int = 2,
) -> int:
    """Add point X[i] with track ``tracks[i]`` ((image_id, point2D_idx) pairs) to ``rec``,
    linking each observation to it, for every track at least ``min_track_length`` long;
    returns how many points were added."""
    added = 0
    for i, elements in enumerate(tracks):
        if len(elements) < min_track_length:
            continue
        track = pycolmap.Track()
        for image_id, k in elements:
            track.add_element(image_id, k)
        point_id = rec.add_point3D(X[i], track)
        for image_id, k in elements:
            rec.image(image_id).set_point3D_for_point2D(k, point_id)
        added += 1
    return added


def ground_truth_model(
    scene_dir: Path,
    output_dir: Path | None = None,
    *,
    image_names: Sequence[str] | None = None,
    num_points: int = 20000,
    max_rel_depth_error: float = 0.01,
    min_track_length: int = 2,
    permute_ids: bool = False,
    seed: int = 0,
) -> pycolmap.Reconstruction:
    """A COLMAP model of the synthetic scene with the exact cameras and poses (all images,
    or ``image_names``) and ``num_points`` scanner points as 3D points with their tracks;
    written (binary) to ``output_dir`` when given. ``permute_ids`` gives the images ids in a
    random order (not the order of their names), to test code that maps image indices."""
    records = read_synthetic(Path(scene_dir))
    by_name = {r.name: r for r in records.images}
    names = list(image_names) if image_names is not None else [r.name for r in records.images]
    if records.scanner is None:
        raise FileNotFoundError(f"No scanner.ply in {scene_dir}")
    rng = np.random.default_rng(seed)
    scanner = read_points(records.scanner)
    X = scanner[rng.choice(len(scanner), size=min(num_points, len(scanner)), replace=False)]

    rec = pycolmap.Reconstruction()
    camera_ids: dict[tuple, int] = {}
    tracks: list[list[tuple[int, int]]] = [[] for _ in range(len(X))]
    ids = np.arange(1, len(names) + 1)
    if permute_ids:
        ids = rng.permutation(ids)
    for image_id, name in zip(ids.tolist(), names, strict=True):
        r = by_name[name]
        key = (r.camera.model, r.camera.width, r.camera.height, r.camera.params)
        if key not in camera_ids:
            cam_id = len(camera_ids) + 1
            cam = pycolmap.Camera.create_from_model_name(
                cam_id, r.camera.model, 1.0, r.camera.width, r.camera.height
            )
            cam.params = list(r.camera.params)
            rec.add_camera_with_trivial_rig(cam)
            camera_ids[key] = cam_id
        idx, uv = _observations(r, _depth_m(r, records.depth_scale), X, max_rel_depth_error)
        image = pycolmap.Image(name=name, camera_id=camera_ids[key], image_id=image_id)
        image.points2D = pycolmap.Point2DList([pycolmap.Point2D(xy) for xy in uv])
        q = r.cam_from_world.quat
        rot = pycolmap.Rotation3d(np.array([q[1], q[2], q[3], q[0]]))  # x, y, z, w
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rot, r.cam_from_world.t))
        for k, i in enumerate(idx):
            tracks[i].append((image_id, k))
    n_added = add_tracks(rec, X, tracks, min_track_length=min_track_length)
    logger.info(
        "ground-truth model: %d images, %d of %d points with tracks", len(names), n_added, len(X)
    )
    if output_dir is not None:
        output_dir = Path(output_dir)
        output_dir.mkdir(parents=True, exist_ok=True)
        rec.write_binary(str(output_dir))
    return rec


def visible_scanner_mask(
    scene_dir: Path,
    image_names: Sequence[str],
    points: NDArray,
    *,
    max_rel_depth_error: float = 0.01,
) -> NDArray[np.bool_]:
    """Which ``points`` at least one of ``image_names`` sees (inside the image, in front,
    agreeing with its ground-truth depth)."""
    records = read_synthetic(Path(scene_dir))
    by_name = {r.name: r for r in records.images}
    seen = np.zeros(len(points), bool)
    for name in image_names:
        r = by_name[name]
        idx, _ = _observations(r, _depth_m(r, records.depth_scale), points, max_rel_depth_error)
        seen[idx] = True
    return seen


@dataclass(frozen=True)
class CloudMetrics:
    """Accuracy and completeness of a dense cloud against a reference cloud."""

    num_points: int
    median_distance: float  # median distance of a dense point to the nearest reference point
    p90_distance: float
    coverage: float  # fraction of (visible) reference points with a dense point within radius
    radius: float


def cloud_metrics(
    dense: NDArray,
    reference: NDArray,
    *,
    radius: float = 0.10,
    reference_mask: NDArray[np.bool_] | None = None,
) -> CloudMetrics:
    """Median/p90 dense-to-reference distance and coverage of the (masked) reference."""
    dense = np.asarray(dense, np.float64)
    reference = np.asarray(reference, np.float64)
    if len(dense) == 0:
        return CloudMetrics(0, float("inf"), float("inf"), 0.0, radius)
    d_acc, _ = cKDTree(reference).query(dense, workers=-1)
    ref = reference if reference_mask is None else reference[reference_mask]
    d_comp, _ = cKDTree(dense).query(ref, distance_upper_bound=radius, workers=-1)
    return CloudMetrics(
        num_points=len(dense),
        median_distance=float(np.median(d_acc)),
        p90_distance=float(np.percentile(d_acc, 90)),
        coverage=float(np.mean(np.isfinite(d_comp))) if len(ref) else 0.0,
        radius=radius,
    )


def mesh_distances(points: NDArray, mesh_path: Path) -> NDArray[np.float64]:
    """Unsigned distance of each point to a triangle mesh (e.g. the synthetic ``mesh.ply``)."""
    mesh = o3d.t.io.read_triangle_mesh(str(mesh_path))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.t.geometry.TriangleMesh(
            mesh.vertex.positions.to(o3d.core.float32), mesh.triangle.indices.to(o3d.core.int32)
        )
    )
    q = o3d.core.Tensor(np.asarray(points, np.float32))
    return scene.compute_distance(q).numpy().astype(np.float64)
