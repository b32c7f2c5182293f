"""The photos of ``python -m descloc.cli localize`` (:mod:`descloc.cli_localize`): collected
from the files and folders given, named, and each one's intrinsics resolved.

A photo's intrinsics, in this order: ``--camera``; the dataset's camera where the photo is
one of the dataset's images (the same name below ``dataset/images`` and the same bytes: the
rule's :func:`~descloc.localization.localizers.query_camera`); its EXIF focal length
(:mod:`descloc.localization.intrinsics`); ``--default-focal-factor``; else none, with the
reason (or, with ``--estimate-focal``, the guess the focal length is estimated from).
"""

from __future__ import annotations

import filecmp
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from descloc.errors import InputError, MissingInputError
from descloc.localization.intrinsics import (
    DEFAULT_FOCAL_FACTOR,
    FovBounds,
    ImpossibleCamera,
    Intrinsics,
    check_camera,
    default_camera,
    exif_camera,
    image_size,
)
from descloc.paths import DatasetPaths

logger = logging.getLogger(__name__)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".ppm", ".pgm", ".webp")


@dataclass
class Photo:
    """One photo to localize: its name in the output, its file, its intrinsics."""

    name: str
    path: Path
    intrinsics: Intrinsics
    estimate_focal: bool = False  # the focal length is estimated with the pose, from the guess


def collect_photos(args: Sequence[Path], images_dir: Path) -> list[tuple[str, Path]]:
    """(name, path) of every photo of ``args`` (files, or folders searched recursively for
    image files), in order. A photo below the dataset's ``images_dir`` is named as the
    dataset names it (its path relative to ``images_dir``); one in a given folder, by its
    path relative to that folder; a given file, by its file name. A missing path or two
    photos of one name are InputErrors."""
    from descloc.datasets.folder import check_name

    out: list[tuple[str, Path]] = []
    images = Path(os.path.abspath(images_dir))
    for arg in args:
        if arg.is_dir():
            for p in arg.rglob("*"):
                if p.is_symlink() and not p.exists():
                    raise MissingInputError(
                        f"{p}: a link to {os.readlink(p)}, which does not exist; remove it or "
                        "its target"
                    )
            files = sorted(
                p for p in arg.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
            )
            if not files:
                raise InputError(f"{arg}: a folder without photos ({', '.join(IMAGE_SUFFIXES)})")
            pairs = [(p.relative_to(arg).as_posix(), p) for p in files]
        elif arg.is_file():
            pairs = [(arg.name, arg)]
        else:
            raise MissingInputError(f"No photo or folder at {arg}")
        for name, path in pairs:
            absolute = Path(os.path.abspath(path))
            if absolute.is_relative_to(images):
                name = absolute.relative_to(images).as_posix()
            out.append((check_name(name, path.parent), path))
    seen: dict[str, Path] = {}
    for name, path in out:
        if name in seen:
            raise InputError(
                f"{path} and {seen[name]} would both be named {name!r}; "
                "localize them in separate runs"
            )
        seen[name] = path
    return out


def _dataset_camera(
    name: str, path: Path, d: DatasetPaths, known: Any, model: Any
) -> Intrinsics | None:
    """The dataset's camera of ``name`` where ``path`` is that dataset image (same bytes)."""
    from descloc.localization.localizers import query_camera

    own = d.images / name
    if not own.is_file():
        return None
    if not (os.path.samefile(own, path) or filecmp.cmp(own, path, shallow=False)):
        return None
    try:
        cam = query_camera(name, known, model() if known is None else None)
    except InputError:
        return None
    from descloc.data import Camera

    camera = Camera(
        model=cam.model.name,
        width=int(cam.width),
        height=int(cam.height),
        params=tuple(float(v) for v in cam.params),
    )
    return Intrinsics(camera, f"the dataset's camera of {name}")


def resolve_intrinsics(
    photos: list[tuple[str, Path]],
    d: DatasetPaths,
    *,
    camera: Any = None,
    focal_factor: float | None = None,
    estimate_focal: bool = False,
    bounds: FovBounds | None = None,
    sizes: dict[Path, tuple[int, int]] | None = None,
) -> list[Photo]:
    """Each photo's intrinsics in the order of the module docstring, each checked
    (:func:`~descloc.localization.intrinsics.check_camera` with ``bounds``); a photo without
    any gets ``Intrinsics(None, reason)``, or with ``estimate_focal`` the guess its focal
    length is estimated from. An unreadable photo, or an impossible camera without
    ``focal_factor`` or ``estimate_focal`` to stand in, is an InputError naming it.
    ``sizes``: the photos' sizes where already read."""
    from descloc.data import has_file, read_cameras, read_meta

    known: Any = None
    if d.meta.is_file() and has_file(read_meta(d.meta), "cameras"):
        known = read_cameras(d.cameras)
    sfm: list[Any] = []

    def model() -> Any:  # the SfM model, read once and only where needed
        import pycolmap

        if not sfm:
            sfm.append(pycolmap.Reconstruction(str(d.model)))
        return sfm[0]

    out = []
    for name, path in photos:
        width, height = (sizes or {}).get(path) or image_size(path)
        if camera is not None:
            out.append(Photo(name, path, _given_camera(camera, width, height, bounds)))
            continue
        found = _dataset_camera(name, path, d, known, model)
        if found is not None and found.camera is not None:
            check_camera(found.camera, width, height, f"{path} ({found.source})", bounds)
        else:
            found = _exif_camera(path, bounds, stand_in=focal_factor is not None or estimate_focal)
        if found.camera is None and estimate_focal:
            guess = default_camera(width, height, focal_factor or DEFAULT_FOCAL_FACTOR)
            f0 = guess.params[0]
            found = Intrinsics(
                guess, f"estimated with the pose from f = {f0:g} px ({found.source})"
            )
            out.append(Photo(name, path, found, estimate_focal=True))
            continue
        if found.camera is None:
            found = _guessed(name, found, width, height, focal_factor)
        out.append(Photo(name, path, found))
    return out


def _given_camera(camera: Any, width: int, height: int, bounds: FovBounds | None) -> Intrinsics:
    """``--camera``, checked, for a photo of its size; else none, saying why."""
    if (camera.width, camera.height) == (width, height):
        return Intrinsics(check_camera(camera, width, height, "--camera", bounds), "--camera")
    return Intrinsics(
        None,
        f"no intrinsics: the photo is {width}x{height}, --camera {camera.width}x{camera.height}",
    )


def _exif_camera(path: Path, bounds: FovBounds | None, *, stand_in: bool) -> Intrinsics:
    """The photo's EXIF camera (or none, saying why); an impossible one is an InputError
    unless something can ``stand_in`` for it (a default focal factor or the focal's
    estimate), when it is warned of and not used."""
    try:
        return exif_camera(path, bounds)
    except ImpossibleCamera as err:
        if not stand_in:
            raise ImpossibleCamera(
                f"{err}; give --camera, --default-focal-factor or --estimate-focal"
            ) from None
        logger.warning("%s; not used", err)
        return Intrinsics(None, str(err).removeprefix(f"{path}: "))


def _guessed(
    name: str, found: Intrinsics, width: int, height: int, focal_factor: float | None
) -> Intrinsics:
    """For a photo without intrinsics (``found`` says why): the default camera of
    ``focal_factor``, else none, saying what to give."""
    if focal_factor is not None:
        logger.warning(
            "%s: %s; guessing f = %g * max(width, height)", name, found.source, focal_factor
        )
        return Intrinsics(
            default_camera(width, height, focal_factor),
            f"--default-focal-factor {focal_factor:g} ({found.source})",
        )
    return Intrinsics(
        None,
        f"no intrinsics: {found.source}; give --camera, --default-focal-factor or --estimate-focal",
    )


__all__ = ["IMAGE_SUFFIXES", "Photo", "collect_photos", "resolve_intrinsics"]
