"""Export a normalised dataset (``results/{dataset}/dataset``) as a ``photos`` dataset
(:mod:`descloc.datasets.photos`): the photos with their EXIF focal length, the scan in a chosen
format, optionally cropped to part of the scene, and the ground truth beside them for
evaluation only. It turns the synthetic scene into what a user with a camera and a laser
scanner has, so that the path from photos and a scan to poses in the scan's frame can be run
and checked against a ground truth the pipeline never sees.

    python -m descloc.datasets.export_photos results/synthetic/dataset DIR --scan e57
    python -m descloc.datasets.export_photos results/synthetic/dataset DIR --scan las \
        --crop 0.7 --move 30 512300 5401200 200

``--move`` puts the scene in survey coordinates (a rotation about z in degrees, then a
translation: easting, northing, height), as a surveyed scan is delivered; the ground truth
moves with it (written in full, float64). ``--crop F`` keeps the scan's points whose x lies
below its F-quantile (F = 0.5: about half the scene).

JPEG photos keep their pixels byte for byte: the EXIF block (FocalLength with the sensor's
FocalPlaneXResolution, exact rationals) is inserted as an APP1 segment, not re-encoded. A
camera EXIF cannot state (principal point off the centre, fx != fy, lens distortion) or a
photo that is not a JPEG goes to ``cameras.csv`` instead.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import struct
from fractions import Fraction
from pathlib import Path

import numpy as np
import pandas as pd

from descloc.data import (
    CAMERA_COLUMNS,
    LAYOUT,
    POSE_COLUMNS,
    Camera,
    images_in,
    read_cameras,
    read_gt_poses,
    read_meta,
    read_split,
)
from descloc.datasets.photos import QUERY_FOLDER
from descloc.errors import InputError
from descloc.localization.intrinsics import (
    EXIF_IFD,
    FOCAL_LENGTH,
    FOCAL_PLANE_RESOLUTION_UNIT,
    FOCAL_PLANE_X_RESOLUTION,
)
from descloc.utils.frame import choose_offset, offset_of
from descloc.utils.geometry import Pose
from descloc.utils.io import write_csv

logger = logging.getLogger(__name__)

UNIT_MM = 4  # FocalPlaneResolutionUnit: millimetres
PIXELS_PER_MM = 200  # the sensor's stated pixel density: any value gives the same focal in px


def exif_expressible(camera: Camera) -> bool:
    """Whether EXIF's focal length (one number, principal point at the centre) is the camera."""
    if camera.model == "SIMPLE_PINHOLE":
        f, cx, cy = camera.params
    elif camera.model == "PINHOLE":
        f, fy, cx, cy = camera.params
        if f != fy:
            return False
    else:
        return False
    return cx == camera.width / 2 and cy == camera.height / 2


def focal_exif(focal_px: float) -> bytes:
    """An APP1 EXIF payload stating ``focal_px`` as FocalLength (mm) and FocalPlaneXResolution."""
    from PIL import Image, TiffImagePlugin

    exif = Image.Exif()
    ifd = exif.get_ifd(EXIF_IFD)
    f_mm = Fraction(focal_px).limit_denominator(10**6) / PIXELS_PER_MM
    ifd[FOCAL_LENGTH] = TiffImagePlugin.IFDRational(f_mm.numerator, f_mm.denominator)
    ifd[FOCAL_PLANE_X_RESOLUTION] = TiffImagePlugin.IFDRational(PIXELS_PER_MM, 1)
    ifd[FOCAL_PLANE_RESOLUTION_UNIT] = UNIT_MM
    payload = exif.tobytes()
    return payload if payload.startswith(b"Exif\x00\x00") else b"Exif\x00\x00" + payload


def insert_exif(jpeg: bytes, payload: bytes) -> bytes:
    """``jpeg`` with an APP1 segment holding ``payload`` right after its SOI marker (any EXIF
    segment it had is dropped); the compressed image data are untouched."""
    if jpeg[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG (no SOI marker)")
    out, i = [jpeg[:2]], 2
    segment = b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload
    out.append(segment)
    while i + 4 <= len(jpeg) and jpeg[i] == 0xFF and 0xE0 <= jpeg[i + 1] <= 0xEF:
        (length,) = struct.unpack(">H", jpeg[i + 2 : i + 4])
        if not (jpeg[i + 1] == 0xE1 and jpeg[i + 4 : i + 10] == b"Exif\x00\x00"):
            out.append(jpeg[i : i + 2 + length])
        i += 2 + length
    out.append(jpeg[i:])
    return b"".join(out)


def export_photos(
    dataset_dir: Path,
    out: Path,
    *,
    scan_suffix: str = ".ply",
    crop_half: bool = False,
    crop: float | None = None,
    move: tuple[float, float, float, float] | None = None,
    ground_truth: bool = True,
) -> Path:
    """Write the ``photos`` dataset of the normalised ``dataset_dir`` to ``out`` (replaced
    whole, atomically). ``crop`` keeps the scan's points below its ``crop``-quantile of x
    (``crop_half``: 0.5). ``move`` (degrees about z, then x, y, z) moves the scan and the
    ground truth, in the user's frame, out of the dataset's local one."""
    from descloc.pointcloud.formats import PointCloud, read_point_cloud, write_point_cloud

    dataset_dir, out = Path(dataset_dir), Path(out)
    meta = read_meta(dataset_dir / LAYOUT["meta"])
    if not meta["files"]["scanner"]:
        raise InputError(f"{dataset_dir}: the dataset has no scan to export")
    table = read_split(dataset_dir / LAYOUT["split"])
    cams = read_cameras(dataset_dir / LAYOUT["cameras"]) if meta["files"]["cameras"] else {}
    gt = read_gt_poses(dataset_dir / LAYOUT["gt_poses"]) if meta["files"]["gt_poses"] else {}
    queries = set(images_in(table, "query"))
    offset = offset_of(meta)  # the dataset's own user frame, then the move
    rot, shift = np.eye(3), offset
    if move is not None:
        from scipy.spatial.transform import Rotation

        rot = Rotation.from_euler("z", move[0], degrees=True).as_matrix()
        shift = rot @ offset + np.asarray(move[1:], dtype=np.float64)
    gt = {n: Pose(p.R @ rot.T, p.t - p.R @ rot.T @ shift) for n, p in gt.items()}
    staging = out.with_name(f".{out.name}.partial")
    if staging.exists():
        shutil.rmtree(staging)
    (staging / "photos").mkdir(parents=True)
    camera_rows, pose_rows, in_exif = [], [], 0
    for name in table.image:
        new = f"{QUERY_FOLDER}/{name}" if name in queries else name
        src = dataset_dir / LAYOUT["images"] / name
        dst = staging / "photos" / new
        dst.parent.mkdir(parents=True, exist_ok=True)
        cam = cams.get(name)
        if cam is not None and src.suffix.lower() in (".jpg", ".jpeg") and exif_expressible(cam):
            dst.write_bytes(insert_exif(src.read_bytes(), focal_exif(cam.params[0])))
            in_exif += 1
        else:
            shutil.copyfile(src, dst)
        if cam is not None:
            camera_rows.append({"image": new, "model": cam.model, "width": cam.width,
                                "height": cam.height,
                                "params": " ".join(f"{p:.10g}" for p in cam.params)})  # fmt: skip
        if name in gt:
            pose_rows.append({"image": new, **gt[name].as_row()})
    if camera_rows and in_exif < len(camera_rows):  # EXIF cannot hold them all
        write_csv(staging / "cameras.csv", pd.DataFrame(camera_rows, columns=CAMERA_COLUMNS))
    if ground_truth and pose_rows:
        write_csv(staging / "ground_truth.csv", pd.DataFrame(pose_rows, columns=POSE_COLUMNS),
                  float_format="%.17g")  # fmt: skip
    cloud = read_point_cloud(dataset_dir / LAYOUT["scanner"])
    crop = 0.5 if crop_half else crop
    if crop is not None:
        cloud = cloud.subset(cloud.points[:, 0] < np.quantile(cloud.points[:, 0], crop))
    # the shift's round part (what a survey's offset would be) goes to the file as an origin
    # (a LAS header's offset, exactly), the rest into the points: the same scene with and
    # without survey coordinates then holds the same LAS integers
    far = choose_offset(cloud.points @ rot.T + shift)
    cloud = PointCloud(cloud.points @ rot.T + (shift - far), cloud.colors)
    write_point_cloud(staging / f"scan{scan_suffix}", cloud, origin=far)
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)
    logger.info(
        "exported %d photos (%d queries, %d with EXIF focal) and a %d-point scan to %s",
        len(table), len(queries), in_exif, len(cloud), out,
    )  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("dataset_dir", type=Path, help="a normalised dataset: results/NAME/dataset")
    ap.add_argument("out", type=Path, help="the photos dataset folder to write")
    ap.add_argument("--scan", default="ply", choices=["ply", "las", "laz", "e57"])
    ap.add_argument("--crop-half", action="store_true", help="keep the scan below median x")
    ap.add_argument("--crop", type=float, metavar="F", help="keep the scan below x's F-quantile")
    ap.add_argument(
        "--move",
        type=float,
        nargs=4,
        metavar=("DEG", "X", "Y", "Z"),
        help="into survey coordinates: rotate DEG about z, then translate",
    )
    ap.add_argument("--no-ground-truth", action="store_true", help="leave ground_truth.csv out")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    export_photos(
        args.dataset_dir, args.out, scan_suffix=f".{args.scan}", crop_half=args.crop_half,
        crop=args.crop, move=tuple(args.move) if args.move else None,
        ground_truth=not args.no_ground_truth,
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
