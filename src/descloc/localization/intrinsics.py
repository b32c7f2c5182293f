"""A new photo's intrinsics, for localizing photos outside a dataset (``descloc.cli
localize``): a camera given on the command line (:func:`parse_camera`), or the focal length
from the photo's EXIF (:func:`exif_camera`), or a guess from the image size
(:func:`default_camera`, COLMAP's ``1.2 * max(width, height)``).

Sizes are the stored pixels, as COLMAP reads them for SIFT: the EXIF orientation is not applied
(:func:`descloc.localization.render_match.read_grey`), so a camera is always the width and
height of the file's pixel grid.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from descloc.datasets.base import CAMERA_MODELS, Camera
from descloc.errors import InputError

EXIF_IFD = 0x8769  # the Exif sub-IFD, where the focal length tags are
FOCAL_LENGTH = 0x920A  # FocalLength, mm
FOCAL_LENGTH_35MM = 0xA405  # FocalLengthIn35mmFilm, mm
FOCAL_PLANE_X_RESOLUTION = 0xA20E  # pixels per FocalPlaneResolutionUnit on the sensor
FOCAL_PLANE_RESOLUTION_UNIT = 0xA210  # 2: inch, 3: cm, 4: mm, 5: um
PIXEL_X_DIMENSION = 0xA002  # the width the camera wrote (before any resizing)
UNIT_MM = {1: 25.4, 2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}  # 1 ("no unit") read as inch, as exiftool
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)  # a 35 mm film frame's diagonal
DEFAULT_FOCAL_FACTOR = 1.2  # COLMAP's guess for a camera without EXIF: 1.2 * max(w, h)


@dataclass(frozen=True)
class Intrinsics:
    """A photo's camera (None when there is none) and where it came from, or why not."""

    camera: Camera | None
    source: str


def parse_camera(text: str) -> Camera:
    """A camera from ``MODEL,WIDTH,HEIGHT,PARAMS...`` (COLMAP's model names and parameter
    order, e.g. ``SIMPLE_PINHOLE,640,480,520,320,240``); an InputError says what is wrong."""
    parts = [p.strip() for p in text.replace(" ", ",").split(",") if p.strip()]
    if len(parts) < 3:
        raise InputError(
            f"--camera {text!r}: expected MODEL,WIDTH,HEIGHT,PARAMS... "
            f"(e.g. SIMPLE_PINHOLE,640,480,520,320,240)"
        )
    model = parts[0].upper()
    if model not in CAMERA_MODELS:
        raise InputError(
            f"--camera {text!r}: unknown camera model {parts[0]!r} "
            f"(one of {', '.join(sorted(CAMERA_MODELS))})"
        )
    try:
        width, height = int(parts[1]), int(parts[2])
        params = tuple(float(p) for p in parts[3:])
    except ValueError:
        raise InputError(
            f"--camera {text!r}: width and height must be integers, the parameters numbers"
        ) from None
    try:
        return Camera(model=model, width=width, height=height, params=params)
    except InputError as err:
        raise InputError(f"--camera {text!r}: {err}") from None


def default_camera(width: int, height: int, factor: float = DEFAULT_FOCAL_FACTOR) -> Camera:
    """SIMPLE_PINHOLE with focal length ``factor * max(width, height)`` and the principal
    point at the image centre (COLMAP's guess, with its ``factor`` 1.2, for a photo without
    EXIF)."""
    if not (math.isfinite(factor) and factor > 0):
        raise InputError(f"the focal factor must be a positive number, got {factor}")
    f = float(factor) * max(width, height)
    return Camera(
        model="SIMPLE_PINHOLE", width=width, height=height, params=(f, width / 2.0, height / 2.0)
    )


def _positive(value: object) -> float | None:
    try:
        v = float(value)  # type: ignore[arg-type]  (PIL's IFDRational, int or float)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def exif_focal_px(tags: dict[int, object], width: int, height: int) -> tuple[float | None, str]:
    """The focal length in pixels of a ``width`` x ``height`` image from its Exif sub-IFD
    ``tags`` and how it was found, or None and why not. FocalLengthIn35mmFilm is the
    focal length of a full-frame lens with the same diagonal field of view, so
    ``f_px = f35 / 43.27 mm * hypot(width, height)`` (whatever the aspect ratio and
    orientation); else FocalLength (mm) times the sensor's FocalPlaneXResolution (pixels per
    FocalPlaneResolutionUnit, scaled by ``width / PixelXDimension`` when the photo was
    resized)."""
    f35 = _positive(tags.get(FOCAL_LENGTH_35MM))
    if f35 is not None:
        f = f35 / FULL_FRAME_DIAGONAL_MM * math.hypot(width, height)
        return f, f"EXIF FocalLengthIn35mmFilm {f35:g} mm"
    f_mm = _positive(tags.get(FOCAL_LENGTH))
    x_res = _positive(tags.get(FOCAL_PLANE_X_RESOLUTION))
    unit = UNIT_MM.get(int(tags.get(FOCAL_PLANE_RESOLUTION_UNIT, 2)))  # type: ignore[call-overload]
    if f_mm is not None and x_res is not None and unit is not None:
        px_per_mm = x_res / unit
        written = _positive(tags.get(PIXEL_X_DIMENSION))
        if written is not None:
            px_per_mm *= width / written
        return f_mm * px_per_mm, f"EXIF FocalLength {f_mm:g} mm and FocalPlaneXResolution"
    if f_mm is not None:
        return None, (
            f"EXIF has FocalLength {f_mm:g} mm but neither FocalLengthIn35mmFilm nor "
            "FocalPlaneXResolution, so the sensor size is unknown"
        )
    return (
        None,
        "no EXIF focal length (FocalLengthIn35mmFilm, or FocalLength with FocalPlaneXResolution)",
    )


def exif_camera(path: str | os.PathLike[str]) -> Intrinsics:
    """The photo's SIMPLE_PINHOLE camera from its EXIF focal length (:func:`exif_focal_px`),
    principal point at the image centre; ``camera`` None, with the reason, where EXIF gives
    none. An unreadable file is an InputError naming it."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as im:
            width, height = im.size
            tags = dict(im.getexif().get_ifd(EXIF_IFD))
    except (OSError, UnidentifiedImageError) as err:
        raise InputError(f"{path}: not an image that can be read ({err})") from None
    f, source = exif_focal_px(tags, width, height)
    if f is None:
        return Intrinsics(None, source)
    camera = Camera(
        model="SIMPLE_PINHOLE", width=width, height=height, params=(f, width / 2.0, height / 2.0)
    )
    return Intrinsics(camera, f"{source}: f = {f:.1f} px")


def image_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """(width, height) of the stored pixels; an unreadable file is an InputError naming it."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except (OSError, UnidentifiedImageError) as err:
        raise InputError(f"{path}: not an image that can be read ({err})") from None


__all__ = [
    "DEFAULT_FOCAL_FACTOR",
    "Intrinsics",
    "default_camera",
    "exif_camera",
    "exif_focal_px",
    "image_size",
    "parse_camera",
]
