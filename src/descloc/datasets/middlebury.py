"""Middlebury multi-view stereo (Seitz et al. 2006): templeRing, dinoRing, ...

Layout::

    <name>_par.txt   first line: number of images; then one line per image
                     ``imgname.png k11 k12 k13 k21 k22 k23 k31 k32 k33 r11 ... r33 t1 t2 t3``
                     the projection is K [R | t], with (R, t) world-to-camera
    *.png            the images (640x480 for the temple and dino sets)
    README.txt       mentions the object's bounding box:
                     ``The (tight) bounding box for the templeRing model is``
                     ``(-0.023121 -0.038009 -0.091940)``
                     ``(0.078626 0.121636 -0.017395)``

Conventions:

- cam_from_world = (R, t) as given (R projected to the nearest rotation).
- Intrinsics: PINHOLE from K. **Decision**: Middlebury's K, like Strecha's, puts integer
  coordinates at pixel centres while COLMAP puts the top-left pixel's centre at (0.5, 0.5),
  so 0.5 is added to the principal point (``pixel_offset=0.5``).
- The bounding box, where README.txt gives one, goes to
  ``extra["bounding_box"] = [[xmin, ymin, zmin], [xmax, ymax, zmax]]``.
- Every number of the par file must be finite: a NaN or infinity in K, R or t is an error
  naming the file, the line and the quantity.
- Image files in the folder that the par file does not list get no pose (a warning).
  Units: metres. No official split.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from descloc.data import Camera, DatasetRecords, ImageRecord
from descloc.datasets.folder import image_size, is_image, require_dir, require_finite
from descloc.datasets.text import parse_floats
from descloc.errors import InputError, MissingInputError
from descloc.utils.geometry import Pose, nearest_rotation

logger = logging.getLogger(__name__)

PIXEL_OFFSET = 0.5  # Middlebury K: integer pixel centres -> COLMAP: centres at +0.5
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_TRIPLE = re.compile(rf"\(\s*({_NUM})[\s,]+({_NUM})[\s,]+({_NUM})\s*\)")
_BBOX_INTRO = re.compile(r"bounding\s+box", re.IGNORECASE)


def find_par_file(root: Path) -> Path:
    pars = sorted(p for p in root.glob("*_par.txt") if p.is_file())
    if not pars:
        raise MissingInputError(f"No Middlebury camera file at {root / '*_par.txt'}")
    if len(pars) > 1:
        raise InputError(f"Several *_par.txt in {root}: {[p.name for p in pars]}")
    return pars[0]


def read_par_file(path: Path) -> list[tuple[str, np.ndarray, Pose, int]]:
    """Per image ``(name, K, cam_from_world, line number)``."""
    with open(path) as f:
        lines = f.readlines()
    content = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip()]
    if not content:
        raise InputError(f"{path}: empty file")
    lineno, first = content[0]
    try:
        n = int(first.split()[0])
    except ValueError:
        raise InputError(f"{path}:{lineno}: expected the number of images, got {first!r}") from None
    rows = []
    for lineno, line in content[1:]:
        tok = line.split()
        if len(tok) != 22:
            raise InputError(
                f"{path}:{lineno}: expected 'name k11..k33 r11..r33 t1 t2 t3' (22 fields), "
                f"got {len(tok)}"
            )
        where = f"{path}:{lineno}"
        vals = parse_floats(tok[1:], where, "field in", line.strip())
        K = require_finite(vals[0:9], where, "K (intrinsics, fields 2-10)").reshape(3, 3)
        R = require_finite(vals[9:18], where, "R (rotation, fields 11-19)").reshape(3, 3)
        t = require_finite(vals[18:21], where, "t (translation, fields 20-22)")
        err = np.abs(R @ R.T - np.eye(3)).max()
        if err > 1e-3 or np.linalg.det(R) < 0:
            raise InputError(f"{path}:{lineno}: R is not a rotation (|R R^T - I| = {err:.2g})")
        rows.append((tok[0], K, Pose(nearest_rotation(R), t), lineno))
    if len(rows) != n:
        raise InputError(f"{path}: the first line says {n} images, the file has {len(rows)}")
    return rows


def read_bounding_box(path: Path) -> list[list[float]] | None:
    """``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` from a Middlebury README, or None."""
    text = path.read_text(errors="replace")
    m = _BBOX_INTRO.search(text)
    if not m:
        return None
    triples = _TRIPLE.findall(text, m.end())[:2]
    if len(triples) < 2:
        return None
    a, b = (np.array([float(v) for v in tr]) for tr in triples)
    return [np.minimum(a, b).tolist(), np.maximum(a, b).tolist()]


def read(root: Path) -> DatasetRecords:
    root = require_dir(Path(root), "Middlebury dataset folder")
    par = find_par_file(root)
    images: list[ImageRecord] = []
    listed: set[str] = set()
    for name, K, pose, lineno in read_par_file(par):
        src = root / name
        if not src.is_file():
            raise MissingInputError(f"No image at {src} (listed in {par}:{lineno})")
        w, h = image_size(src)
        images.append(
            ImageRecord(
                name=name,
                source=src,
                cam_from_world=pose,
                camera=Camera.pinhole(K, w, h, pixel_offset=PIXEL_OFFSET),
            )
        )
        listed.add(name)
    extra_files = sorted(
        p for p in root.iterdir() if p.is_file() and is_image(p) and p.name not in listed
    )
    if extra_files:
        logger.warning(
            "middlebury %s: %d images not in %s get no pose (e.g. %s)",
            root,
            len(extra_files),
            par.name,
            [p.name for p in extra_files[:3]],
        )
        images += [ImageRecord(name=p.name, source=p) for p in extra_files]
    extra = {}
    readme = root / "README.txt"
    if readme.is_file():
        bbox = read_bounding_box(readme)
        if bbox is not None:
            extra["bounding_box"] = bbox
        else:
            logger.warning("middlebury %s: no bounding box found", readme)
    logger.info("middlebury %s: %d images, %d with ground truth", root, len(images), len(listed))
    return DatasetRecords(images=images, units="m", extra=extra)
