"""A plain folder of images: no split, no poses, no intrinsics.

Every image file (jpg, jpeg, png, tif, tiff, bmp; case-insensitive) under ``root``, recursively,
sorted by its relative path; files and folders whose name starts with '.' are skipped. The
image name is the path relative to ``root`` (subfolders kept, '/' separated).

Every photo is decoded whole when it is read (:func:`decode_image`), so that a truncated file,
one cut before its pixel data or a decompression bomb stops the ingestion with one line naming
it, not a step later (COLMAP, the localization) with a wrong result. A name with a control
character (a newline shifts every line of COLMAP's text files) and a link to nothing are
refused, naming them.

This module also holds the small helpers the other readers share (image listing, whole
decoding, image size from the file header, required files and folders, and the check that
parsed numbers are finite: ``float()`` accepts ``nan`` and ``inf``, so every reader refuses
them through :func:`require_finite`, naming the file and line).
"""

from __future__ import annotations

import logging
import os
import unicodedata
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from descloc.data import DatasetRecords, ImageRecord
from descloc.errors import InputError, MissingInputError
from descloc.utils.images import decode_image

logger = logging.getLogger(__name__)

IMAGE_EXTENSIONS = frozenset({".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp"})


def is_image(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_EXTENSIONS


def check_name(name: str, where: object) -> str:
    """``name`` (a photo's name or relative path) where it has no control character (a
    newline, a tab, ...: they break the line-based files COLMAP and the workflow write);
    else an InputError showing it escaped."""
    bad = [c for c in name if unicodedata.category(c) == "Cc"]
    if bad:
        raise InputError(
            f"{where}: the photo name {name!r} has a control character ({bad[0]!r}); rename it"
        )
    return name


def list_images(folder: Path) -> list[Path]:
    """Image files under ``folder`` (recursive, hidden entries skipped), sorted by their
    path relative to ``folder``. A name with a control character (:func:`check_name`) or a
    link to nothing is an InputError naming it."""
    found = []
    for p in folder.rglob("*"):
        rel = p.relative_to(folder)
        if any(part.startswith(".") for part in rel.parts):
            continue
        check_name(rel.as_posix(), folder)
        if p.is_symlink() and not p.exists():
            raise MissingInputError(
                f"{p}: a link to {os.readlink(p)}, which does not exist; remove it or its target"
            )
        if p.is_file() and is_image(p):
            found.append(p)
    return sorted(found, key=lambda p: p.relative_to(folder).as_posix())


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image, read from its header (the pixels are not decoded)."""
    try:
        with Image.open(path) as im:
            w, h = im.size
    except FileNotFoundError:
        raise MissingInputError(f"No image at {path}") from None
    except OSError as e:
        raise InputError(f"Cannot read the image header of {path}: {e}") from e
    return int(w), int(h)


def require_dir(path: Path, what: str = "dataset folder") -> Path:
    if not path.is_dir():
        raise MissingInputError(f"No {what} at {path}")
    return path


def require_file(path: Path, what: str = "file") -> Path:
    if not path.is_file():
        raise MissingInputError(f"No {what} at {path}")
    return path


def require_finite(values: ArrayLike, where: object, what: str) -> NDArray[np.float64]:
    """``values`` (numbers already parsed) as a float array; an :class:`InputError`
    ``"{where}: {what} is not finite (...)"`` if any of them is NaN or infinite.

    ``where`` says where the values come from: ``f"{path}:{lineno}"`` for a text file (the
    1-based line of the values), else the file or model folder and the image or key."""
    arr = np.asarray(values, dtype=np.float64)
    if not np.isfinite(arr).all():
        shown = " ".join(f"{v:g}" for v in arr.ravel())
        raise InputError(f"{where}: {what} is not finite ({shown})")
    return arr


def read(root: Path) -> DatasetRecords:
    root = require_dir(Path(root))
    paths = list_images(root)
    if not paths:
        raise InputError(
            f"No images (.{', .'.join(sorted(e[1:] for e in IMAGE_EXTENSIONS))}) under {root}"
        )
    for p in paths:
        decode_image(p)
    images = [ImageRecord(name=p.relative_to(root).as_posix(), source=p) for p in paths]
    logger.info("folder %s: %d images", root, len(images))
    return DatasetRecords(images=images, units="model units")
