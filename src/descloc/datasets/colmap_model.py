"""A COLMAP model plus its images (e.g. COLMAP's South Building).

Layout::

    images/...            the images (subfolders allowed; names are relative to images/)
    sparse/ or sparse/0/  a COLMAP model, binary or text (cameras, images, points3D, ...)

Conventions:

- Ground truth = the cam_from_world of the model's registered images (already COLMAP's
  world-to-camera convention); images on disk that the model lacks, or that it holds
  unregistered, get no pose. The unit is "model units" (COLMAP's own arbitrary scale).
- Intrinsics: the model's camera, kept exactly as COLMAP has it (same model name and
  parameters, COLMAP pixel convention) where the model is one this project writes
  (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV); other models get no intrinsics
  (a warning).
- Every camera's parameters and every registered image's pose must be finite: a NaN or
  infinity is an error naming the model folder and the camera id or image name (the binary
  files have no lines to point at).
- No official split. Model images missing from images/ are skipped with a warning.
"""

from __future__ import annotations

import logging
from pathlib import Path

import pycolmap

from descloc.data import CAMERA_MODELS, Camera, DatasetRecords, ImageRecord
from descloc.datasets.folder import list_images, require_dir, require_finite
from descloc.errors import InputError, MissingInputError
from descloc.utils.geometry import Pose

logger = logging.getLogger(__name__)

_MODEL_FILES = ("cameras.bin", "cameras.txt")


def _has_model(d: Path) -> bool:
    return d.is_dir() and any((d / f).is_file() for f in _MODEL_FILES)


def find_model(root: Path) -> Path:
    """The model folder: ``sparse/`` if it holds a model, else ``sparse/0/``."""
    sparse = root / "sparse"
    for d in (sparse, sparse / "0"):
        if _has_model(d):
            others = sorted(p.name for p in sparse.iterdir() if p.is_dir() and p.name != "0")
            if d != sparse and others:
                logger.warning("colmap %s: using model 0; ignoring models %s", sparse, others)
            return d
    raise MissingInputError(
        f"No COLMAP model (cameras.bin or cameras.txt) in {sparse} or {sparse / '0'}"
    )


def camera_from_colmap(cam: pycolmap.Camera) -> Camera | None:
    """A :class:`Camera` with the same model and parameters, or None if unsupported."""
    model = cam.model.name
    if model not in CAMERA_MODELS:
        return None
    return Camera(
        model=model,
        width=int(cam.width),
        height=int(cam.height),
        params=tuple(float(p) for p in cam.params),
    )


def read(root: Path) -> DatasetRecords:
    root = require_dir(Path(root), "COLMAP dataset folder")
    image_dir = require_dir(root / "images", "image folder")
    model_dir = find_model(root)
    try:
        rec = pycolmap.Reconstruction(str(model_dir))
    except Exception as e:  # pycolmap raises plain RuntimeError/ValueError on bad files
        raise InputError(f"Cannot read the COLMAP model in {model_dir}: {e}") from e

    cameras: dict[int, Camera | None] = {}
    for cid, cam in rec.cameras.items():
        require_finite(cam.params, f"{model_dir}: camera {cid}", f"a {cam.model.name} parameter")
        cameras[cid] = camera_from_colmap(cam)
        if cameras[cid] is None:
            logger.warning(
                "colmap %s: camera %d has unsupported model %s; its images get no intrinsics",
                model_dir,
                cid,
                cam.model.name,
            )

    by_name: dict[str, tuple[Pose | None, Camera | None]] = {}
    for im in rec.images.values():
        pose = None
        if im.has_pose:
            T = im.cam_from_world()
            where = f"{model_dir}: image {im.name!r}"
            R = require_finite(T.rotation.matrix(), where, "pose (cam_from_world rotation)")
            t = require_finite(T.translation, where, "pose (cam_from_world translation)")
            pose = Pose(R, t.copy())
        by_name[im.name.replace("\\", "/")] = (pose, cameras.get(im.camera_id))

    images: list[ImageRecord] = []
    for p in list_images(image_dir):
        name = p.relative_to(image_dir).as_posix()
        pose, cam = by_name.pop(name, (None, None))
        images.append(ImageRecord(name=name, source=p, cam_from_world=pose, camera=cam))
    if not images:
        raise InputError(f"No images under {image_dir}")
    if by_name:
        logger.warning(
            "colmap %s: %d model images not found in %s (e.g. %s); skipped",
            model_dir,
            len(by_name),
            image_dir,
            sorted(by_name)[:3],
        )
    logger.info(
        "colmap %s: %d images, %d registered in %s (%d cameras, %d points)",
        root,
        len(images),
        sum(r.cam_from_world is not None for r in images),
        model_dir,
        rec.num_cameras(),
        rec.num_points3D(),
    )
    return DatasetRecords(images=images, units="model units")
