"""A new photo's intrinsics, for localizing photos outside a dataset (``descloc.cli
localize``): a camera given on the command line (:func:`parse_camera`), or the focal length
from the photo's EXIF (:func:`exif_camera`), or a guess from the image size
(:func:`default_camera`, COLMAP's ``1.2 * max(width, height)``); every camera is checked
before use (:func:`check_camera`: a focal length giving a field of view a photo camera can
have, the principal point inside the image, the camera the photo's size). Where a photo has no
usable focal length, :func:`estimate_focal_pose` finds it together with the pose.

Sizes are the stored pixels, as COLMAP reads them for SIFT: the EXIF orientation is not applied
(:func:`descloc.localization.render_match.read_grey`), so a camera is always the width and
height of the file's pixel grid.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from descloc.data import CAMERA_MODELS, Camera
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
# the COLMAP models' focal lengths and principal point, by parameter index
FOCAL_IDX = {"SIMPLE_PINHOLE": (0,), "SIMPLE_RADIAL": (0,), "RADIAL": (0,), "PINHOLE": (0, 1),
             "OPENCV": (0, 1)}  # fmt: skip
PRINCIPAL_IDX = {m: (len(f), len(f) + 1) for m, f in FOCAL_IDX.items()}


@dataclass(frozen=True)
class FovBounds:
    """The fields of view (degrees, across the image's larger side) a camera may have
    (config ``ingest.min_fov_deg`` / ``ingest.max_fov_deg``): outside them no real photo
    camera exists, and P3P on such a camera gives a far-off pose that still registers."""

    min_deg: float = 10.0
    max_deg: float = 150.0

    def __post_init__(self) -> None:
        if not 0 < self.min_deg < self.max_deg < 180:
            raise InputError(
                f"min_fov_deg must be > 0 and below max_fov_deg, and max_fov_deg below 180, "
                f"got {self.min_deg:g} and {self.max_deg:g}"
            )

    @classmethod
    def of(cls, params: dict) -> FovBounds:
        """The bounds of a dataset's validated ``params`` (section ingest)."""
        return cls(float(params["ingest"]["min_fov_deg"]), float(params["ingest"]["max_fov_deg"]))

    def focal_range(self, width: int, height: int) -> tuple[float, float]:
        """The focal lengths (pixels) within the bounds for a ``width`` x ``height`` image."""
        side = max(width, height) / 2.0
        return (
            side / math.tan(math.radians(self.max_deg) / 2),
            side / math.tan(math.radians(self.min_deg) / 2),
        )


class ImpossibleCamera(InputError):
    """A camera no real photo can have (:func:`check_camera`); the message names the photo
    and the value."""


def field_of_view_deg(focal: float, side: int) -> float:
    """The field of view (degrees) across ``side`` pixels of a pinhole of focal ``focal``."""
    return math.degrees(2.0 * math.atan(side / (2.0 * focal)))


def check_camera(
    camera: Camera, width: int, height: int, photo: object, bounds: FovBounds | None = None
) -> Camera:
    """``camera`` where the ``width`` x ``height`` photo ``photo`` (its name or path) can
    have it: the camera's size is the photo's, each focal length is positive and gives a
    field of view across the image's larger side within ``bounds`` (:class:`FovBounds`), the
    principal point lies inside the image. Else an :class:`ImpossibleCamera` naming the photo
    and the value, so that no pose is computed from it."""
    bounds = bounds or FovBounds()
    if (camera.width, camera.height) != (width, height):
        raise ImpossibleCamera(
            f"{photo}: the camera is {camera.width}x{camera.height}, the photo {width}x{height}"
        )
    side = max(width, height)
    for i in FOCAL_IDX[camera.model]:
        f = camera.params[i]
        if not f > 0:
            raise ImpossibleCamera(f"{photo}: {camera.model} focal length {f:g} px is not positive")
        fov = field_of_view_deg(f, side)
        if not bounds.min_deg <= fov <= bounds.max_deg:
            raise ImpossibleCamera(
                f"{photo}: {camera.model} focal length {f:g} px gives a field of view {fov:.3g} "
                f"deg across {side} px, outside {bounds.min_deg:g}-{bounds.max_deg:g} deg "
                "(min_fov_deg, max_fov_deg of the config section ingest): no photo camera has it"
            )
    cx, cy = (camera.params[i] for i in PRINCIPAL_IDX[camera.model])
    if not (0.0 <= cx <= width and 0.0 <= cy <= height):
        raise ImpossibleCamera(
            f"{photo}: {camera.model} principal point ({cx:g}, {cy:g}) is outside the "
            f"{width}x{height} image"
        )
    return camera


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
    if f_mm is not None and x_res is not None:
        raw = tags.get(FOCAL_PLANE_RESOLUTION_UNIT, 2)
        try:
            unit = UNIT_MM[int(raw)]  # type: ignore[call-overload]
        except (TypeError, ValueError, KeyError):
            raise InputError(
                f"EXIF FocalPlaneResolutionUnit {raw!r} is not a unit (1, 2: inch, 3: cm, "
                "4: mm, 5: um)"
            ) from None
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


def exif_camera(path: str | os.PathLike[str], bounds: FovBounds | None = None) -> Intrinsics:
    """The photo's SIMPLE_PINHOLE camera from its EXIF focal length (:func:`exif_focal_px`),
    principal point at the image centre; ``camera`` None, with the reason, where EXIF gives
    none. An unreadable file or bad EXIF units are an InputError naming the photo, a focal
    length outside ``bounds`` an :class:`ImpossibleCamera` (:func:`check_camera`)."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as im:
            width, height = im.size
            tags = dict(im.getexif().get_ifd(EXIF_IFD))
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as err:
        raise InputError(f"{path}: not an image that can be read ({err})") from None
    try:
        f, source = exif_focal_px(tags, width, height)
    except InputError as err:
        raise InputError(f"{path}: {err}") from None
    if f is None:
        return Intrinsics(None, source)
    camera = Camera(
        model="SIMPLE_PINHOLE", width=width, height=height, params=(f, width / 2.0, height / 2.0)
    )
    try:
        check_camera(camera, width, height, path, bounds)
    except ImpossibleCamera as err:
        raise ImpossibleCamera(f"{err}; from {source}") from None
    return Intrinsics(camera, f"{source}: f = {f:.1f} px")


# score-ordered prefixes of the matches the focal length is sought in (then all of them):
# P4Pf draws 4 matches, so a 5 % inlier share takes 160,000 samples on all matches and far
# fewer on the best-scored ones, where the right matches gather
FOCAL_PREFIXES = (100, 300)
FOCAL_TRIALS = 20_000  # P4Pf samples at most, per prefix


def estimate_focal_pose(
    points2D: Any,
    points3D: Any,
    guess: Camera,
    *,
    scores: Any | None,
    options: Any,
    bounds: FovBounds | None = None,
) -> tuple[Any, Camera | None]:
    """The pose and the focal length of a SIMPLE_PINHOLE camera together, from 2D-3D matches
    (``points2D`` (N, 2) pixels, ``points3D`` (N, 3)) and a camera ``guess`` (its size and
    principal point are kept, its focal length only starts the search).

    COLMAP's P4Pf in LO-RANSAC with the focal length refined
    (``pycolmap.estimate_and_refine_absolute_pose``) on the best-scored ``FOCAL_PREFIXES`` of
    the matches and on all of them; the candidate with the most inliers among all the
    matches has its focal length refined once more on those inliers, is checked against
    ``bounds`` (:func:`check_camera`), and the pose is then estimated with that camera by the
    project's P3P + MLESAC with its verification (:func:`~descloc.localization.robust.
    estimate_pose`, ``options`` a PoseOptions). Returns that PoseResult and the camera, or an
    unregistered PoseResult with the reason and None.

    Long: one estimate in three steps that share the matches, the threshold and the best
    candidate: P4Pf on each prefix, the focal length refined on the best one's inliers, the
    camera checked and the pose estimated again.
    """
    import numpy as np
    import pycolmap

    from descloc.localization.robust import _failure, estimate_pose

    if guess.model != "SIMPLE_PINHOLE":
        raise ValueError(f"the focal length is estimated for SIMPLE_PINHOLE, not {guess.model}")
    uv = np.asarray(points2D, dtype=np.float64).reshape(-1, 2)
    X = np.asarray(points3D, dtype=np.float64).reshape(-1, 3)
    n = len(uv)
    if n < 4:
        return _failure(n, 0, f"too few matches to estimate the focal length: {n} (P4Pf: 4)"), None
    order = np.argsort(-np.asarray(scores), kind="stable") if scores is not None else np.arange(n)
    w, h = guess.width, guess.height
    cx, cy = guess.params[1], guess.params[2]
    threshold = float(options.inlier_threshold_px)
    estimation = pycolmap.AbsolutePoseEstimationOptions()
    estimation.estimate_focal_length = True
    estimation.ransac.max_error = threshold
    estimation.ransac.min_inlier_ratio = 0.01
    estimation.ransac.max_num_trials = FOCAL_TRIALS
    estimation.ransac.random_seed = int(options.seed)
    refinement = pycolmap.AbsolutePoseRefinementOptions()
    refinement.refine_focal_length = True

    def within(f: float, rigid: Any) -> np.ndarray:
        Xc = X @ rigid.rotation.matrix().T + rigid.translation
        z = Xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            proj = f * Xc[:, :2] / z[:, None] + (cx, cy)
        return (z > 0) & (np.linalg.norm(proj - uv, axis=1) <= threshold)

    best: tuple[int, float, Any] | None = None
    for m in sorted({min(k, n) for k in FOCAL_PREFIXES} | {n}):
        camera = guess.to_pycolmap()
        idx = order[:m]
        found = pycolmap.estimate_and_refine_absolute_pose(
            uv[idx], X[idx], camera, estimation, refinement
        )
        if found is None or not camera.params[0] > 0:
            continue
        f = float(camera.params[0])
        inliers = within(f, found["cam_from_world"])
        if best is None or inliers.sum() > best[0]:
            best = (int(inliers.sum()), f, found["cam_from_world"])
    if best is None or best[0] < 4:
        return _failure(n, 0, "no pose and focal length found (P4Pf)"), None
    _, f, rigid = best
    inliers = within(f, rigid)
    camera = guess.to_pycolmap()
    camera.params = [f, cx, cy]
    refined = pycolmap.refine_absolute_pose(
        rigid, uv[inliers], X[inliers], np.ones(int(inliers.sum()), bool), camera, refinement
    )
    if refined is not None and np.isfinite(camera.params[0]) and camera.params[0] > 0:
        f = float(camera.params[0])
    found_camera = Camera(model="SIMPLE_PINHOLE", width=w, height=h, params=(f, cx, cy))
    try:
        check_camera(found_camera, w, h, "the estimated camera", bounds)
    except ImpossibleCamera as err:
        return _failure(n, 0, str(err)), None
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    res = estimate_pose(uv, X, K, (w, h), scores=scores, options=options)
    return res, found_camera if res.registered else None


def image_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """(width, height) of the stored pixels, the photo decoded whole
    (:func:`descloc.utils.images.decode_image`); an unreadable, truncated or oversized
    file is an InputError naming it."""
    from descloc.utils.images import decode_image

    return decode_image(Path(path))


__all__ = [
    "DEFAULT_FOCAL_FACTOR",
    "FovBounds",
    "ImpossibleCamera",
    "Intrinsics",
    "check_camera",
    "default_camera",
    "estimate_focal_pose",
    "exif_camera",
    "exif_focal_px",
    "field_of_view_deg",
    "image_size",
    "parse_camera",
]
