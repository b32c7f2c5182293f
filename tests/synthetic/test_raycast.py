"""The ray caster's depth maps agree with the mesh: scanner points land on the rendered depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from fixtures.synthetic_files import mesh_raycaster, read_depth, read_poses, read_scanner

pytestmark = pytest.mark.slow  # runs the workflow, a reconstruction or a rendering


def test_depth_agrees_with_mesh(scene_dir: Path) -> None:
    """Scanner points (on the mesh) projected with the true pose land on the rendered depth.

    Depth is z of the pixel-centre ray, stored in mm. On a plane, inverse depth is affine in
    the image, so a plane fitted to the inverse depth of the 4x4 pixel centres around a point
    predicts its depth exactly up to the 0.5 mm quantisation; 5 mm bounds that with margin.
    Points whose 4x4 neighbourhood is not one plane (depth edges, creases) are left out.
    Points behind the rendered surface must be occluded (checked by casting a ray to each
    point in mesh.ply), and points visible that way must agree with the depth map.
    """
    rc = mesh_raycaster(scene_dir)
    pts, _ = read_scanner(scene_dir)
    poses = read_poses(scene_dir)
    K = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]])
    oy, ox = np.mgrid[-1:3, -1:3]
    design = np.stack([np.ones(16), ox.ravel(), oy.ravel()], axis=1)
    fit = np.linalg.pinv(design)  # (3, 16)
    fractions = []
    for name, pose in poses.items():
        depth = read_depth(scene_dir, name)
        x = pose.transform(pts)
        z = x[:, 2]
        front = z > 0.3
        uv = (x[front] @ K.T)[:, :2] / z[front, None]
        zz, pp = z[front], pts[front]
        # pixel centres are at integer + 0.5
        gx, gy = uv[:, 0] - 0.5, uv[:, 1] - 0.5
        inside = (gx >= 1) & (gy >= 1) & (gx < 638) & (gy < 478)
        gx, gy, zz, pp = gx[inside], gy[inside], zz[inside], pp[inside]
        x0, y0 = np.floor(gx).astype(int), np.floor(gy).astype(int)
        nb = depth[y0[:, None] + oy.ravel(), x0[:, None] + ox.ravel()]  # (N, 16)
        inv = 1.0 / np.where(nb > 0, nb, 1.0)
        coef = inv @ fit.T  # (N, 3) inverse-depth plane
        resid_m = np.abs(inv - coef @ design.T) * nb**2  # residuals in metres of depth
        smooth = np.all(nb > 0, axis=1) & (resid_m.max(axis=1) < 0.002)
        d = 1.0 / (coef[:, 0] + coef[:, 1] * (gx - x0) + coef[:, 2] * (gy - y0))
        err = (zz - d)[smooth]
        assert len(err) > 500, name
        # independent visibility: is the first hit on the way to the point the point itself?
        centre = pose.center
        rays = np.concatenate([np.broadcast_to(centre, pp.shape), pp - centre], 1)[smooth]
        t = rc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        dist = np.linalg.norm(rays[:, 3:], axis=1)
        visible = t * dist > dist - 0.01
        agree = np.abs(err) < 0.005
        assert np.mean(agree[visible]) > 0.99, name
        assert np.mean(~visible[err > 0.02]) > 0.99, name  # behind the depth = occluded
        assert np.mean(err < -0.02) < 0.005, name  # nothing in front of the rendered surface
        assert np.median(np.abs(err[agree])) < 0.001, name
        fractions.append(np.mean(agree))
    assert np.mean(fractions) > 0.6  # most of the surface in view is visible
