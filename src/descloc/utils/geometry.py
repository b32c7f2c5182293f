"""Rotations, poses and projections.

Conventions (docs/conventions.md): poses are world-to-camera, ``x_cam = R @ x_world + t``;
the camera centre is ``c = -R.T @ t``; quaternions are unit, w first; pixel coordinates
follow COLMAP (the centre of the top-left pixel is (0.5, 0.5)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]


def quat_from_rotmat(R: ArrayLike) -> Array:
    """Unit quaternion (w, x, y, z), w >= 0, of a 3x3 rotation matrix."""
    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat(scalar_first=True)
    return q if q[0] >= 0 else -q


def rotmat_from_quat(q: ArrayLike) -> Array:
    """3x3 rotation matrix of a quaternion (w, x, y, z); the quaternion is normalised first."""
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"Not a valid quaternion: {q}")
    return Rotation.from_quat(q / norm, scalar_first=True).as_matrix()


def nearest_rotation(M: ArrayLike) -> Array:
    """The rotation matrix closest to M in the Frobenius norm (SVD projection, det +1)."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


@dataclass(frozen=True)
class Pose:
    """A world-to-camera rigid transform ``x_cam = R @ x_world + t``."""

    R: Array  # (3, 3) cam_from_world rotation
    t: Array  # (3,) cam_from_world translation

    @staticmethod
    def from_quat_t(q: ArrayLike, t: ArrayLike) -> Pose:
        return Pose(rotmat_from_quat(q), np.asarray(t, dtype=np.float64).reshape(3))

    @staticmethod
    def from_center(R: ArrayLike, center: ArrayLike) -> Pose:
        """Pose from a world-to-camera rotation and the camera centre in world coordinates."""
        R = np.asarray(R, dtype=np.float64)
        return Pose(R, -R @ np.asarray(center, dtype=np.float64).reshape(3))

    @staticmethod
    def from_world_from_cam(M: ArrayLike) -> Pose:
        """Pose from a 4x4 (or 3x4) camera-to-world matrix."""
        M = np.asarray(M, dtype=np.float64)
        R_wc = nearest_rotation(M[:3, :3])
        return Pose.from_center(R_wc.T, M[:3, 3])

    @property
    def quat(self) -> Array:
        return quat_from_rotmat(self.R)

    @property
    def center(self) -> Array:
        """Camera centre in world coordinates, (3,)."""
        return -self.R.T @ self.t

    @property
    def viewing_direction(self) -> Array:
        """The optical axis (camera +z) in world coordinates, (3,)."""
        return self.R[2].copy()

    def as_row(self) -> dict[str, float]:
        """The pose as the columns ``qw,qx,qy,qz,tx,ty,tz`` of the project's pose CSV files."""
        q, t = self.quat, self.t
        return dict(
            zip(("qw", "qx", "qy", "qz", "tx", "ty", "tz"), map(float, [*q, *t]), strict=True)
        )

    def transform(self, points3D: ArrayLike) -> Array:
        """World points (N, 3) into the camera frame (N, 3)."""
        return np.asarray(points3D, dtype=np.float64) @ self.R.T + self.t


def project(K: ArrayLike, pose: Pose, points3D: ArrayLike) -> tuple[Array, Array]:
    """Pinhole projection of world points (N, 3): pixels (N, 2) and depths (N,)."""
    x = pose.transform(points3D)
    z = x[:, 2]
    uvw = x @ np.asarray(K, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    return uv, z


def rotation_error_deg(R_gt: ArrayLike, R_est: ArrayLike) -> float:
    """Angle of R_gt R_est^T in degrees (docs/evaluation.md, with the 180/pi erratum fixed)."""
    c = (np.trace(np.asarray(R_gt) @ np.asarray(R_est).T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
