"""Bundler (Snavely et al.) output: ``list.txt`` + a v0.3 bundle file + images, as released
for Photo Tourism's Notre Dame.

Layout::

    list.txt        one line per camera, in bundle order: ``images/xxx.jpg [0 focal]``
    bundle.out      or bundle/bundle.out, or exactly one ``*.out`` in the root
                    (the Notre Dame zip names it ``notredame.out``)
    images/...      the images, at the paths list.txt gives (relative to the root)

Bundle v0.3: a ``# Bundle file v0.3`` comment line, ``<num_cameras> <num_points>``, then per
camera 5 lines: ``f k1 k2``, three rows of R, one row t (points follow and are not read).

Conventions:

- A camera with f == 0 is unregistered: its image gets no pose and no intrinsics.
- Every number read must be finite: a NaN or infinity (in any spelling ``float()`` accepts)
  in the bundle file's counts or camera lines, or in list.txt's focal column, is an error
  naming the file, the line and the quantity.
- Bundler: P = R X + t, projection p = -P / P_z, the camera looks down -z with y up;
  pixel (origin at the image centre, y up) = f r(p) p with r(p) = 1 + k1 |p|^2 + k2 |p|^4.
  COLMAP looks down +z with y down, so cam_from_world = (D R, D t) with D = diag(1, -1, -1)
  (rows 2 and 3 of R and entries 2 and 3 of t negated). Then COLMAP's normalised point is
  (p_x, -p_y) and the same polynomial applies: RADIAL (f, w/2, h/2, k1, k2), i.e.
  u = w/2 + f r p_x, v = h/2 - f r p_y; with k1 = k2 = 0, SIMPLE_PINHOLE (f, w/2, h/2), the
  same projection, which COLMAP's undistortion copies instead of resampling (for a RADIAL
  camera it crops a pixel off the image and moves the principal point by half a pixel).
  The principal point is taken as the geometric centre (w/2, h/2) in COLMAP's convention;
  Bundler's own centre convention may differ from it by half a pixel, which is below its
  calibration accuracy.
- Image names are the list.txt paths with a leading ``images/`` removed. Units: "model
  units". No official split.
"""

from __future__ import annotations

import logging
from pathlib import Path, PurePosixPath

import numpy as np

from descloc.data import Camera, DatasetRecords, ImageRecord
from descloc.datasets.folder import image_size, require_dir, require_file, require_finite
from descloc.datasets.text import content_lines, parse_floats
from descloc.errors import InputError, MissingInputError
from descloc.utils.geometry import Pose, nearest_rotation

logger = logging.getLogger(__name__)

BUNDLER_TO_COLMAP = np.diag([1.0, -1.0, -1.0])


def find_bundle_file(root: Path) -> Path:
    for cand in (root / "bundle.out", root / "bundle" / "bundle.out"):
        if cand.is_file():
            return cand
    outs = sorted(p for p in root.glob("*.out") if p.is_file())
    if len(outs) == 1:
        return outs[0]
    if outs:
        raise InputError(
            f"Several bundle files in {root}: {[p.name for p in outs]}; name one bundle.out"
        )
    raise MissingInputError(
        f"No bundle file at {root / 'bundle.out'}, {root / 'bundle' / 'bundle.out'} "
        f"or {root / '*.out'}"
    )


def read_list(path: Path) -> list[tuple[str, int]]:
    """The image paths of a ``list.txt`` with their line numbers."""
    require_file(path, "Bundler image list")
    out = []
    for lineno, line in content_lines(path):
        tok = line.split()
        if len(tok) not in (1, 3):
            raise InputError(f"{path}:{lineno}: expected 'image [0 focal]', got {line!r}")
        if len(tok) == 3:
            where = f"{path}:{lineno}"
            vals = parse_floats(tok[1:], where, "focal in", line)
            require_finite(vals, where, "'0 focal' (focal length column)")
        out.append((tok[0], lineno))
    return out


class _Lines:
    """Numeric lines of a bundle file, with their line numbers for errors."""

    def __init__(self, path: Path) -> None:
        self.path = path
        with open(path) as f:
            self.lines = f.readlines()
        self.i = 0

    def numbers(self, n: int, what: str) -> list[float]:
        while self.i < len(self.lines) and not self.lines[self.i].strip():
            self.i += 1
        if self.i >= len(self.lines):
            raise InputError(f"{self.path}: unexpected end of file while reading {what}")
        self.i += 1
        line = self.lines[self.i - 1]
        tok = line.split()
        try:
            vals = [float(v) for v in tok]
        except ValueError:
            vals = []
        if len(vals) != n or len(tok) != n:
            raise InputError(
                f"{self.path}:{self.i}: expected {n} numbers ({what}), got {line.strip()!r}"
            )
        require_finite(vals, f"{self.path}:{self.i}", what)
        return vals


def read_bundle_cameras(path: Path) -> list[tuple[float, float, float, np.ndarray, np.ndarray]]:
    """Per camera ``(f, k1, k2, R, t)`` in Bundler's own convention."""
    lines = _Lines(path)
    if lines.lines and lines.lines[0].lstrip().startswith("#"):
        if "v0.3" not in lines.lines[0]:
            logger.warning("bundler %s: header %r is not v0.3", path, lines.lines[0].strip())
        lines.i = 1
    n_cams, n_points = lines.numbers(2, "<num_cameras> <num_points>")
    if n_cams != int(n_cams) or n_cams < 0:
        raise InputError(f"{path}:{lines.i}: invalid camera count {n_cams}")
    cams = []
    for k in range(int(n_cams)):
        f, k1, k2 = lines.numbers(3, f"camera {k}: f k1 k2")
        R = np.array([lines.numbers(3, f"camera {k}: rotation row {j + 1}") for j in range(3)])
        t = np.array(lines.numbers(3, f"camera {k}: translation"))
        cams.append((f, k1, k2, R, t))
    logger.debug("bundler %s: %d cameras, %d points", path, n_cams, n_points)
    return cams


def cam_from_world_from_bundler(R: np.ndarray, t: np.ndarray) -> Pose:
    """COLMAP cam_from_world of a Bundler camera (R, t)."""
    return Pose(nearest_rotation(BUNDLER_TO_COLMAP @ R), BUNDLER_TO_COLMAP @ t)


def read(root: Path) -> DatasetRecords:
    root = require_dir(Path(root), "Bundler dataset folder")
    list_path = root / "list.txt"
    entries = read_list(list_path)
    bundle = find_bundle_file(root)
    cams = read_bundle_cameras(bundle)
    if len(cams) != len(entries):
        raise InputError(
            f"{bundle} has {len(cams)} cameras but {list_path} lists {len(entries)} images"
        )
    images: list[ImageRecord] = []
    for (listed, lineno), (f, k1, k2, R, t) in zip(entries, cams, strict=True):
        src = root / listed
        if not src.is_file():
            raise MissingInputError(f"No image at {src} (listed in {list_path}:{lineno})")
        rel = PurePosixPath(listed.replace("\\", "/"))
        if rel.parts and rel.parts[0] == "images" and len(rel.parts) > 1:
            rel = PurePosixPath(*rel.parts[1:])
        rec = ImageRecord(name=rel.as_posix(), source=src)
        if f != 0.0:
            err = np.abs(R @ R.T - np.eye(3)).max()
            if err > 1e-3 or np.linalg.det(R) < 0:
                raise InputError(
                    f"{bundle}: camera {len(images)} ({listed}) has a rotation that is not "
                    f"orthonormal (|R R^T - I| = {err:.2g}, det {np.linalg.det(R):.3g})"
                )
            rec.cam_from_world = cam_from_world_from_bundler(R, t)
            w, h = image_size(src)
            if k1 == 0.0 and k2 == 0.0:  # no distortion: nothing for undistortion to resample
                rec.camera = Camera(model="SIMPLE_PINHOLE", width=w, height=h,
                                    params=(f, w / 2, h / 2))  # fmt: skip
            else:
                rec.camera = Camera(model="RADIAL", width=w, height=h,
                                    params=(f, w / 2, h / 2, k1, k2))  # fmt: skip
        images.append(rec)
    n_reg = sum(r.cam_from_world is not None for r in images)
    logger.info("bundler %s: %d images, %d registered (%s)", root, len(images), n_reg, bundle.name)
    return DatasetRecords(images=images, units="model units")
