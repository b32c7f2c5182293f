"""Your own photos and your own scan: a folder of photos, a laser scan in metres, no camera
poses. With ``align.method: scan`` the reconstruction is registered to the scan
(:mod:`descloc.steps.align_scan`) and the scan is the map.

Layout of the dataset folder::

    photos/            every image below it (recursively); the name is the path below photos/
      queries/         optional: the photos to localize (split.method official); without it,
                       split.method list / every_nth / random chooses them
    scan.e57           the scan: exactly one scan.{e57,las,laz,ply,pcd}, or the dataset's
                       `scanner:` key names it
    cameras.csv        optional: known intrinsics (image,model,width,height,params, COLMAP's
                       camera models); else each photo's EXIF focal length where it has one
    ground_truth.csv   optional, for evaluation only: image,qw,qx,qy,qz,tx,ty,tz
                       (world-to-camera in the scan's frame); align.method scan never reads it

Intrinsics are all or nothing: where some photos have neither a cameras.csv row nor an EXIF
focal length, none are given and COLMAP estimates every camera (with a warning naming one).
Every photo is decoded whole (:func:`descloc.utils.images.decode_image`), and every camera
of cameras.csv or EXIF is checked against the photo's actual size and the field-of-view bounds
(:func:`descloc.localization.intrinsics.check_camera`): a camera no photo can have stops the
ingestion with one line naming the photo and the value.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from descloc.data import DatasetRecords, ImageRecord, read_cameras, read_gt_poses
from descloc.datasets.folder import list_images, require_dir
from descloc.errors import InputError, MissingInputError
from descloc.pointcloud.formats import SUPPORTED_SUFFIXES
from descloc.utils.images import decode_image

if TYPE_CHECKING:
    from descloc.localization.intrinsics import FovBounds

logger = logging.getLogger(__name__)

QUERY_FOLDER = "queries"
T = TypeVar("T")


def find_scan(root: Path, scanner: str | Path | None = None) -> Path | None:
    """The dataset's scan: ``root / scanner`` where the dataset's ``scanner:`` key names one
    (whatever ``scan.*`` files there are), else the one ``scan.*`` file of a supported
    point-cloud format in ``root``, or None."""
    if scanner is not None:
        return root / scanner
    found = sorted(p for p in root.glob("scan.*") if p.suffix.lower() in SUPPORTED_SUFFIXES)
    if len(found) > 1:
        raise InputError(
            f"{root}: more than one scan ({', '.join(p.name for p in found)}); keep one or "
            "name it with the dataset's `scanner:` key"
        )
    return found[0] if found else None


def _per_photo(table: dict[str, T], path: Path, names: set[str], photos: Path) -> dict[str, T]:
    """``table`` (read from ``path``), refused where it names a photo not in ``photos``."""
    unknown = sorted(set(table) - names)
    if unknown:
        raise InputError(f"{path}: image {unknown[0]!r} is not in {photos}")
    return table


def read(
    root: Path, *, fov_bounds: FovBounds | None = None, scanner: str | Path | None = None
) -> DatasetRecords:
    """The photos, the split where photos/queries/ exists, intrinsics (cameras.csv or EXIF,
    each checked against the photo and ``fov_bounds``, default
    :class:`~descloc.localization.intrinsics.FovBounds`), the scan (the dataset's
    ``scanner:`` key, relative to ``root``, else :func:`find_scan`'s one ``scan.*``) and, for
    evaluation only, ground_truth.csv."""
    from descloc.localization.intrinsics import check_camera, exif_camera

    root = require_dir(Path(root))
    photos = root / "photos"
    if not photos.is_dir():
        raise MissingInputError(f"{root}: no photos/ folder (the photos go there)")
    paths = list_images(photos)
    if not paths:
        raise InputError(f"{photos}: no images")
    has_queries = (photos / QUERY_FOLDER).is_dir()
    images = []
    for p in paths:
        name = p.relative_to(photos).as_posix()
        split = None
        if has_queries:
            split = "query" if name.split("/", 1)[0] == QUERY_FOLDER else "train"
        images.append(ImageRecord(name=name, source=p, split=split))  # type: ignore[arg-type]
    names = {r.name for r in images}
    sizes = {r.name: decode_image(r.source) for r in images}

    cameras_path = root / "cameras.csv"
    if cameras_path.is_file():
        known = _per_photo(read_cameras(cameras_path), cameras_path, names, photos)
        for r in images:
            r.camera = known.get(r.name)
            if r.camera is not None:
                where = f"{cameras_path}: {r.source}"
                check_camera(r.camera, *sizes[r.name], where, fov_bounds)
        how = "cameras.csv"
    else:
        for r in images:
            r.camera = exif_camera(r.source, fov_bounds).camera
        how = "EXIF"
    missing = [r.name for r in images if r.camera is None]
    if missing:
        logger.warning(
            "%s: %d of %d photos have no intrinsics from %s (e.g. %s); COLMAP estimates "
            "every camera", root, len(missing), len(images), how, missing[0],
        )  # fmt: skip
        for r in images:
            r.camera = None

    truth = root / "ground_truth.csv"
    if truth.is_file():
        gt = _per_photo(read_gt_poses(truth), truth, names, photos)
        for r in images:
            r.cam_from_world = gt.get(r.name)
    scan = find_scan(root, scanner)
    logger.info(
        "photos %s: %d photos (%s), scan %s, ground truth for evaluation: %s", root,
        len(images), f"{sum(r.split == 'query' for r in images)} in queries/" if has_queries
        else "no queries/ folder", scan.name if scan else "none (give `scanner:`)",
        "yes" if truth.is_file() else "no",
    )  # fmt: skip
    return DatasetRecords(images=images, units="m", scanner=scan)
