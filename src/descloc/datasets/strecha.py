"""Strecha et al. 2008 multi-view benchmark (Herz-Jesus-P25, fountain-P11, ...).

Layout (as in openMVG's SfM_quality_evaluation copy)::

    images/NNNN.jpg                       the images
    images/K.txt                          the shared 3x3 intrinsic matrix
    gt_dense_cameras/NNNN.jpg.camera      per image, 9 lines of numbers:
        1-3  K (3x3), pixels, origin top-left
        4    radial distortion ``0 0 0`` (the images are undistorted)
        5-7  R (3x3), CAMERA-TO-WORLD: its columns are the camera axes in world coordinates
        8    camera centre C in world coordinates (metres, the laser-scan frame)
        9    image width and height

Conventions:

- cam_from_world: rotation R^T, translation -R^T C (R projected to the nearest rotation first;
  the files give 6 significant digits).
- Intrinsics: PINHOLE from the per-image K (K.txt for an image without a camera file).
  **Decision**: Strecha's K, like Middlebury's, puts integer coordinates at pixel centres
  (origin = centre of the top-left pixel), while COLMAP puts the top-left pixel's centre at
  (0.5, 0.5); so 0.5 is added to the principal point (``pixel_offset=0.5``).
- The image size comes from the image header and must agree with the camera file's.
- Every number must be finite: a NaN or infinity (in any spelling ``float()`` accepts) in a
  camera file or in K.txt is an error naming the file, the line and the quantity.
- Images without a camera file get no pose (a warning). Units: metres. No official split.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from descloc.data import Camera, DatasetRecords, ImageRecord
from descloc.datasets.folder import image_size, list_images, require_dir, require_finite
from descloc.datasets.text import content_lines, parse_floats
from descloc.errors import InputError
from descloc.utils.geometry import Pose, nearest_rotation

logger = logging.getLogger(__name__)

PIXEL_OFFSET = 0.5  # Strecha K: integer pixel centres -> COLMAP: centres at +0.5
CAMERA_DIR = "gt_dense_cameras"
# (numbers on the line, what they are) of each line of a .camera file, and of K.txt
_K_ROWS = ((3, "K (intrinsics)"),) * 3
_CAMERA_ROWS = (
    *_K_ROWS,
    (3, "radial distortion"),
    *((3, "R (camera-to-world rotation)"),) * 3,
    (3, "camera centre"),
    (2, "image size"),
)


def _numeric_lines(path: Path, rows_spec: tuple[tuple[int, str], ...]) -> list[list[float]]:
    """The non-blank lines of ``path``, each ``rows_spec[i][0]`` finite numbers."""
    rows: list[list[float]] = []
    for lineno, line in content_lines(path):
        where = f"{path}:{lineno}"
        if len(rows) >= len(rows_spec):
            raise InputError(f"{where}: unexpected extra line {line!r}")
        size, what = rows_spec[len(rows)]
        vals = parse_floats(line.split(), where, "line", line)
        if len(vals) != size:
            raise InputError(f"{where}: expected {size} numbers, got {len(vals)}")
        rows.append(require_finite(vals, where, what).tolist())
    if len(rows) != len(rows_spec):
        raise InputError(f"{path}: expected {len(rows_spec)} lines of numbers, got {len(rows)}")
    return rows


def read_K(path: Path) -> np.ndarray:
    """A 3x3 matrix file such as ``images/K.txt``."""
    return np.array(_numeric_lines(path, _K_ROWS))


def read_camera_file(path: Path) -> tuple[np.ndarray, Pose, tuple[int, int]]:
    """``(K, cam_from_world, (width, height))`` of a ``.camera`` file."""
    rows = _numeric_lines(path, _CAMERA_ROWS)
    K = np.array(rows[0:3])
    radial = np.array(rows[3])
    R_world_from_cam = np.array(rows[4:7])
    C = np.array(rows[7])
    w, h = rows[8]
    if np.any(radial != 0):
        logger.warning("strecha %s: non-zero radial distortion %s ignored", path, radial)
    err = np.abs(R_world_from_cam @ R_world_from_cam.T - np.eye(3)).max()
    if err > 1e-3 or np.linalg.det(R_world_from_cam) < 0:
        raise InputError(f"{path}: lines 5-7 are not a rotation (|R R^T - I| = {err:.2g})")
    R_wc = nearest_rotation(R_world_from_cam)
    return K, Pose.from_center(R_wc.T, C), (int(w), int(h))


def read(root: Path) -> DatasetRecords:
    root = require_dir(Path(root), "Strecha dataset folder")
    image_dir = require_dir(root / "images", "image folder")
    cam_dir = require_dir(root / CAMERA_DIR, "camera folder")
    k_path = image_dir / "K.txt"
    K_shared = read_K(k_path) if k_path.is_file() else None
    paths = list_images(image_dir)
    if not paths:
        raise InputError(f"No images under {image_dir}")
    images: list[ImageRecord] = []
    no_camera = []
    for p in paths:
        name = p.relative_to(image_dir).as_posix()
        w, h = image_size(p)
        rec = ImageRecord(name=name, source=p)
        cam_file = cam_dir / f"{name}.camera"
        if cam_file.is_file():
            K, pose, size = read_camera_file(cam_file)
            if size != (w, h):
                raise InputError(
                    f"{cam_file}: camera is for {size[0]}x{size[1]} but {p} is {w}x{h}"
                )
            if K_shared is not None and not np.allclose(K, K_shared, rtol=1e-4, atol=1e-3):
                logger.debug("strecha %s: K differs from %s", cam_file, k_path)
            rec.cam_from_world = pose
            rec.camera = Camera.pinhole(K, w, h, pixel_offset=PIXEL_OFFSET)
        else:
            no_camera.append(name)
            if K_shared is not None:
                rec.camera = Camera.pinhole(K_shared, w, h, pixel_offset=PIXEL_OFFSET)
        images.append(rec)
    if no_camera:
        logger.warning(
            "strecha %s: %d images have no camera file in %s (e.g. %s)",
            root,
            len(no_camera),
            cam_dir,
            no_camera[:3],
        )
    logger.info(
        "strecha %s: %d images, %d with ground truth",
        root,
        len(images),
        len(images) - len(no_camera),
    )
    return DatasetRecords(images=images, units="m")
