"""The writers of :mod:`descloc.datasets.export_formats`, one per paper format (what each
writes, and refuses, is in that module's docstring), and what they share: the normalised
dataset as they read it (:func:`read_normalized`), camera and number formatting, and the
deterministic zip members (fixed timestamps and modes, images and inner archives stored).
"""

from __future__ import annotations

import io
import logging
import math
import os
import re
import shutil
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import BinaryIO

import numpy as np

from descloc.data import (
    LAYOUT,
    Camera,
    Split,
    has_file,
    read_cameras,
    read_gt_poses,
    read_meta,
    read_split,
)
from descloc.datasets import bundler, cambridge, sevenscenes
from descloc.datasets.folder import image_size, is_image
from descloc.errors import InputError, MissingInputError
from descloc.utils.geometry import Pose

logger = logging.getLogger(__name__)

ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest a zip can hold: fixed, for identical archives
_STORED_SUFFIXES = (".png", ".jpg", ".jpeg", ".zip")  # compressed already
_FILE_MODE = 0o100644
_DIR_MODE = 0o040755


def _zip_info(name: str, *, is_dir: bool = False) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
    info.create_system = 3  # Unix, so that the modes below are read
    if is_dir:
        info.external_attr = (_DIR_MODE << 16) | 0x10  # MS-DOS directory flag
        info.compress_type = zipfile.ZIP_STORED
    else:
        info.external_attr = _FILE_MODE << 16
        stored = name.lower().endswith(_STORED_SUFFIXES)
        info.compress_type = zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED
    return info


def write_members(fh: BinaryIO, members: Sequence[Member]) -> None:
    """A zip of ``members`` and their folders, in name order, into the open file ``fh``."""
    by_name: dict[str, bytes | Path] = {}
    for name, content in members:
        if name in by_name:  # pragma: no cover - the writers make unique names
            raise AssertionError(f"two archive members named {name!r}")
        by_name[name] = content
        parent = PurePosixPath(name).parent
        while str(parent) != ".":
            by_name.setdefault(f"{parent}/", b"")
            parent = parent.parent
    with zipfile.ZipFile(fh, "w") as zf:
        for name in sorted(by_name):
            content = by_name[name]
            if name.endswith("/"):
                zf.writestr(_zip_info(name, is_dir=True), b"")
            elif isinstance(content, bytes):
                zf.writestr(_zip_info(name), content, compresslevel=6)
            else:
                info = _zip_info(name)
                info.file_size = content.stat().st_size
                with open(content, "rb") as src, zf.open(info, "w") as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)


# --------------------------------------------------------------------------- export


CAMBRIDGE_HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"
CAMBRIDGE_MAX_ABS_POSITION = cambridge.MAX_ABS_POSITION  # the reader skips rows farther out
SEVENSCENES_CAMERA = Camera(
    model="PINHOLE", width=640, height=480,
    params=(sevenscenes.FOCAL, sevenscenes.FOCAL, *sevenscenes.PRINCIPAL_POINT),
)  # fmt: skip
SEVENSCENES_INVALID_DEPTH = 65535
BUNDLER_TO_COLMAP = bundler.BUNDLER_TO_COLMAP


@dataclass(frozen=True, kw_only=True)
class NormalizedImage:
    """One image of a normalised dataset, with what the dataset knows about it."""

    name: str
    source: Path
    split: Split
    pose: Pose | None
    camera: Camera | None
    depth: Path | None


@dataclass(frozen=True, kw_only=True)
class NormalizedDataset:
    """The images of a normalised dataset folder (sorted by name) and its depth scale."""

    root: Path
    images: list[NormalizedImage]
    depth_scale: float | None  # metres per depth-map unit, where the dataset has depth maps


@dataclass(frozen=True, kw_only=True)
class ExportResult:
    """What :func:`export_dataset` wrote."""

    archive: Path
    sha256: str  # hex digest of the archive, also in ``archive`` + ".sha256"
    names_csv: Path
    names: dict[str, str]  # image name in the dataset -> the name the format's reader gives it


# Member of an archive: its path inside the archive and its content (bytes, or a file).
Member = tuple[str, bytes | Path]


# --------------------------------------------------------------------------- reading


def read_normalized(dataset_dir: str | os.PathLike[str]) -> NormalizedDataset:
    """The images of the normalised dataset at ``dataset_dir`` with their split, ground
    truth, intrinsics and depth map (per ``dataset.json``'s ``files``)."""
    root = Path(dataset_dir)
    if not root.is_dir():
        raise MissingInputError(f"No normalised dataset folder at {root}")
    meta = read_meta(root / LAYOUT["meta"])
    table = read_split(root / LAYOUT["split"])
    cams = read_cameras(root / LAYOUT["cameras"]) if has_file(meta, "cameras") else {}
    poses = read_gt_poses(root / LAYOUT["gt_poses"]) if has_file(meta, "gt_poses") else {}
    split_path = root / LAYOUT["split"]
    seen: set[str] = set()
    images = []
    for i, (name, split) in enumerate(zip(table.image, table.split, strict=True)):
        where = f"{split_path}:{i + 2}: image {name!r}"
        if not isinstance(name, str) or not name:
            raise InputError(f"{split_path}:{i + 2}: no image name")
        parts = PurePosixPath(name).parts
        if name.startswith("/") or "\\" in name or ".." in parts or re.match(r"^[A-Za-z]:", name):
            raise InputError(f"{where}: not a relative '/'-separated name inside images/")
        if name in seen:
            raise InputError(f"{where}: listed twice")
        seen.add(name)
        source = root / LAYOUT["images"] / name
        if not source.is_file():
            raise MissingInputError(f"{where}: no image at {source}")
        depth = root / "depth" / f"{name}.png"
        images.append(
            NormalizedImage(
                name=name,
                source=source,
                split=split,
                pose=poses.get(name),
                camera=cams.get(name),
                depth=depth if depth.is_file() else None,
            )
        )
    if not images:
        raise InputError(f"{split_path}: no images")
    scale = meta.get("depth_scale_m")
    return NormalizedDataset(
        root=root,
        images=sorted(images, key=lambda r: r.name),
        depth_scale=float(scale) if scale is not None else None,
    )


# --------------------------------------------------------------------------- cameras


def general_params(camera: Camera) -> tuple[float, ...]:
    """The camera as OPENCV parameters (fx, fy, cx, cy, k1, k2, p1, p2): every model this
    project writes is one with some of them fixed (RADIAL's k1, k2 are OPENCV's)."""
    p = camera.params
    if camera.model == "SIMPLE_PINHOLE":
        return (p[0], p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0)
    if camera.model == "PINHOLE":
        return (*p, 0.0, 0.0, 0.0, 0.0)
    if camera.model == "SIMPLE_RADIAL":
        return (p[0], p[0], p[1], p[2], p[3], 0.0, 0.0, 0.0)
    if camera.model == "RADIAL":
        return (p[0], p[0], p[1], p[2], p[3], p[4], 0.0, 0.0)
    if camera.model == "OPENCV":
        return tuple(p)
    raise InputError(f"Unknown camera model: {camera.model}")


def _describe(camera: Camera) -> str:
    params = ", ".join(f"{v:.10g}" for v in camera.params)
    return f"{camera.model}({params}) at {camera.width}x{camera.height}"


def _check_disk_size(dataset: Path, image: NormalizedImage, camera: Camera, fmt: str) -> None:
    """The reader of ``fmt`` takes the image size from the file: it must be the camera's."""
    w, h = image_size(image.source)
    if (w, h) != (camera.width, camera.height):
        raise InputError(
            f"{dataset}: image {image.name!r} is {w}x{h} on disk but its camera is "
            f"{camera.width}x{camera.height}; the {fmt} reader takes the size from the file"
        )


def centred_focal(camera: Camera, *, radial: bool) -> tuple[float, float, float] | None:
    """``(f, k1, k2)`` if the camera is RADIAL (f, w/2, h/2, k1, k2) (with ``radial``) or
    SIMPLE_PINHOLE (f, w/2, h/2) (without: k1 = k2 = 0), else None."""
    fx, fy, cx, cy, k1, k2, p1, p2 = general_params(camera)
    if fx != fy or cx != camera.width / 2 or cy != camera.height / 2 or p1 != 0 or p2 != 0:
        return None
    if not radial and (k1 != 0 or k2 != 0):
        return None
    return fx, k1, k2


# --------------------------------------------------------------------------- numbers, names


def _num(value: float) -> str:
    """Shortest text that reads back as the same float."""
    return repr(float(value))


def _sci(value: float, exponent_digits: int = 2) -> str:
    """``%.16e`` (17 significant digits, exact) with ``exponent_digits`` exponent digits."""
    mantissa, exp = f"{float(value):.16e}".split("e")
    sign, digits = exp[0], exp[1:].lstrip("0") or "0"
    return f"{mantissa}e{sign}{digits.zfill(exponent_digits)}"


def _frame_suffix(name: str) -> str:
    suffix = PurePosixPath(name).suffix.lower()
    return ".jpg" if suffix == ".jpeg" else suffix


def _sequences(images: Sequence[NormalizedImage]) -> list[tuple[Split, list[NormalizedImage]]]:
    """The images grouped by (folder, split), in folder-name order with the queries first
    within a folder; each group's images in name order: the sequences of a video format."""
    groups: dict[tuple[str, bool], list[NormalizedImage]] = {}
    for im in images:  # sorted by name
        key = (str(PurePosixPath(im.name).parent), im.split == "train")  # query first
        groups.setdefault(key, []).append(im)
    return [(groups[key][0].split, groups[key]) for key in sorted(groups)]


# --------------------------------------------------------------------------- formats


def _cambridge(
    data: NormalizedDataset, root: str, stride: int, work: Path
) -> tuple[list[Member], dict[str, str]]:
    where = data.root
    for im in data.images:
        if im.pose is None:
            raise InputError(
                f"{where}: image {im.name!r} has no ground-truth pose; the cambridge lists "
                "hold only posed images"
            )
        centre = im.pose.center
        if np.linalg.norm(centre) > CAMBRIDGE_MAX_ABS_POSITION:
            raise InputError(
                f"{where}: image {im.name!r} has its camera centre {np.round(centre, 3)} "
                f"farther than {CAMBRIDGE_MAX_ABS_POSITION:g} from the origin, which the "
                "cambridge reader skips as absurd"
            )
        if im.camera is not None:
            if centred_focal(im.camera, radial=False) is None:
                raise InputError(
                    f"{where}: image {im.name!r} has camera {_describe(im.camera)}, which "
                    "the cambridge format (SIMPLE_PINHOLE f, w/2, h/2) cannot express: it "
                    "needs fx == fy, the principal point at the image centre and no distortion"
                )
            _check_disk_size(where, im, im.camera, "cambridge")
    members: list[Member] = []
    names: dict[str, str] = {}
    rows: dict[Split, list[str]] = {"train": [], "query": []}
    nvm: list[str] = []
    for seq, (split, group) in enumerate(_sequences(data.images), start=1):
        if len(group) > 99999:
            raise InputError(f"{where}: more than 99999 images in one cambridge sequence")
        for k, im in enumerate(group, start=1):
            stem = f"seq{seq}/frame{k:05d}"
            name = stem + _frame_suffix(im.name)
            names[im.name] = name
            members.append((name, im.source))
            pose = im.pose
            assert pose is not None
            centre, quat = pose.center, pose.quat
            rows[split].append(" ".join([name, *map(_num, centre), *map(_num, quat)]))
            if im.camera is not None:
                f = im.camera.params[0]
                values = [_num(f), *map(_num, quat), *map(_num, centre), "0", "0"]
                nvm.append(" ".join([stem + ".jpg", *values]))
    for fname, split in (("dataset_train.txt", "train"), ("dataset_test.txt", "query")):
        text = CAMBRIDGE_HEADER + "".join(f"{row}\n" for row in rows[split])
        members.append((fname, text.encode()))
    nvm_text = (
        "NVM_V3\n\n"
        + f"{len(nvm)}\n"
        + "".join(f"{line}\n" for line in nvm)
        + "\n0\n\n0\n\n"  # no points; the empty model that ends the model list
        + "#the last part of NVM file points to the PLY files\n"
        + "#the first number is the number of associated PLY files\n"
        + "#each following number gives a model-index that has PLY\n"
        + "0\n"
    )
    members.append(("reconstruction.nvm", nvm_text.encode()))
    return members, names


def _pose_text(pose: Pose) -> str:
    """A 7-Scenes ``.pose.txt``: the 4x4 camera-to-world matrix."""
    M = np.eye(4)
    M[:3, :3] = pose.R.T
    M[:3, 3] = pose.center
    return "".join("".join(f"{_sci(v, 3)}\t" for v in row) + "\n" for row in M)


def _png_bytes(image: NormalizedImage) -> tuple[bytes, bool]:
    """The image as PNG: its own bytes if it is one, else decoded by Pillow and encoded
    (True: converted)."""
    raw = image.source.read_bytes()
    if raw.startswith(b"\x89PNG\r\n\x1a\n"):
        return raw, False
    from PIL import Image

    with Image.open(io.BytesIO(raw)) as im:
        buf = io.BytesIO()
        im.convert("RGB").save(buf, format="PNG")
    return buf.getvalue(), True


def _encode_png(array: np.ndarray) -> bytes:
    import cv2

    ok, png = cv2.imencode(".png", array)
    if not ok:  # pragma: no cover - cv2 fails only on unsupported arrays
        raise OSError("PNG encoding failed")
    return png.tobytes()


def _depth_bytes(
    data: NormalizedDataset, image: NormalizedImage, invalid: Callable[[], bytes]
) -> bytes:
    """The 7-Scenes depth map of ``image``: uint16 millimetres, 65535 where unknown."""
    if image.depth is None or data.depth_scale is None:
        return invalid()
    if not math.isclose(data.depth_scale, 0.001, rel_tol=1e-12):
        logger.warning(
            "7scenes: depth maps of %s are in units of %g m, not millimetres: not exported",
            data.root,
            data.depth_scale,
        )
        return invalid()
    import cv2

    depth = cv2.imread(str(image.depth), cv2.IMREAD_UNCHANGED)
    w, h = SEVENSCENES_CAMERA.width, SEVENSCENES_CAMERA.height
    if depth is None or depth.dtype != np.uint16 or depth.shape != (h, w):
        raise InputError(
            f"{image.depth}: depth map of image {image.name!r} is not a {w}x{h} uint16 PNG"
        )
    depth = depth.copy()
    depth[depth == 0] = SEVENSCENES_INVALID_DEPTH
    return _encode_png(depth)


def _sevenscenes(
    data: NormalizedDataset, root: str, stride: int, work: Path
) -> tuple[list[Member], dict[str, str]]:
    where = data.root
    want = general_params(SEVENSCENES_CAMERA)
    for im in data.images:
        cam = im.camera
        if cam is None:
            raise InputError(
                f"{where}: image {im.name!r} has no intrinsics; the 7scenes reader gives every "
                f"frame {_describe(SEVENSCENES_CAMERA)}"
            )
        size = (cam.width, cam.height) == (SEVENSCENES_CAMERA.width, SEVENSCENES_CAMERA.height)
        if not size or general_params(cam) != want:
            raise InputError(
                f"{where}: image {im.name!r} has camera {_describe(cam)}; the 7scenes reader "
                f"gives every frame the fixed {_describe(SEVENSCENES_CAMERA)}"
            )
        _check_disk_size(where, im, cam, "7scenes")
    invalid_png: list[bytes] = []

    def invalid() -> bytes:
        if not invalid_png:
            h, w = SEVENSCENES_CAMERA.height, SEVENSCENES_CAMERA.width
            invalid_png.append(_encode_png(np.full((h, w), SEVENSCENES_INVALID_DEPTH, np.uint16)))
        return invalid_png[0]

    members: list[Member] = []
    names: dict[str, str] = {}
    split_lines: dict[Split, list[str]] = {"train": [], "query": []}
    converted = 0
    for seq, (split, group) in enumerate(_sequences(data.images), start=1):
        folder = f"seq-{seq:02d}"
        if stride * len(group) > 1_000_000:
            raise InputError(f"{where}: more than 999999 frames in one 7scenes sequence")
        split_lines[split].append(f"sequence{seq}")
        frames: list[Member] = []
        for i, im in enumerate(group):
            color, was_converted = _png_bytes(im)
            converted += was_converted
            depth = _depth_bytes(data, im, invalid)
            pose = _pose_text(im.pose).encode() if im.pose is not None else None
            for j in range(stride):  # frame stride * i is the image, the others its copies
                stem = f"{folder}/frame-{stride * i + j:06d}"
                if j == 0:
                    names[im.name] = f"{stem}.color.png"
                frames += [(f"{stem}.color.png", color), (f"{stem}.depth.png", depth)]
                if pose is not None:
                    frames.append((f"{stem}.pose.txt", pose))
        inner = work / f"{folder}.zip"
        with open(inner, "wb") as fh:
            write_members(fh, frames)
        members.append((f"{folder}.zip", inner))
    if converted:
        logger.warning(
            "7scenes: %d images are not PNG: written as PNG with the pixels Pillow decodes "
            "(not the same bytes)",
            converted,
        )
    for fname, split in (("TrainSplit.txt", "train"), ("TestSplit.txt", "query")):
        members.append((fname, "".join(f"{s}\n" for s in split_lines[split]).encode()))
    return members, names


def _colmap(
    data: NormalizedDataset, root: str, stride: int, work: Path
) -> tuple[list[Member], dict[str, str]]:
    import pycolmap

    where = data.root
    for im in data.images:
        name = PurePosixPath(im.name)
        if any(p.startswith(".") for p in name.parts) or not is_image(Path(im.name)):
            raise InputError(
                f"{where}: image {im.name!r}: the colmap reader lists only image files "
                "(jpg, jpeg, png, tif, tiff, bmp) outside hidden folders"
            )
        if (im.pose is None) != (im.camera is None):
            has = "a pose but no camera" if im.camera is None else "a camera but no pose"
            raise InputError(
                f"{where}: image {im.name!r} has {has}; a COLMAP model holds a camera for each "
                "registered image, and pycolmap writes no unregistered image"
            )
    rec = pycolmap.Reconstruction()
    camera_ids: dict[tuple, int] = {}
    image_id = 0
    for im in data.images:
        if im.pose is None or im.camera is None:
            continue
        key = (im.camera.model, im.camera.width, im.camera.height, im.camera.params)
        if key not in camera_ids:
            camera_ids[key] = len(camera_ids) + 1
            cam = pycolmap.Camera(
                camera_id=camera_ids[key],
                model=im.camera.model,
                width=im.camera.width,
                height=im.camera.height,
                params=np.asarray(im.camera.params, dtype=np.float64),
            )
            rec.add_camera_with_trivial_rig(cam)
        image_id += 1
        image = pycolmap.Image(name=im.name, camera_id=camera_ids[key], image_id=image_id)
        w, x, y, z = im.pose.quat
        rotation = pycolmap.Rotation3d(np.array([x, y, z, w]))
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rotation, im.pose.t))
    members: list[Member] = [(f"images/{im.name}", im.source) for im in data.images]
    model = work / "sparse"
    model.mkdir()
    rec.write_binary(str(model))
    for fname in ("cameras.bin", "images.bin", "points3D.bin"):
        members.append((f"sparse/{fname}", model / fname))
    return members, {im.name: im.name for im in data.images}


def _bundler(
    data: NormalizedDataset, root: str, stride: int, work: Path
) -> tuple[list[Member], dict[str, str]]:
    where = data.root
    cams: list[tuple[float, float, float] | None] = []
    for im in data.images:
        if re.search(r"\s", im.name):
            raise InputError(
                f"{where}: image {im.name!r}: list.txt cannot hold a name with white space"
            )
        if (im.pose is None) != (im.camera is None):
            has = "a pose but no camera" if im.camera is None else "a camera but no pose"
            raise InputError(
                f"{where}: image {im.name!r} has {has}; a Bundler camera is registered (both) "
                "or not (neither)"
            )
        if im.camera is None:
            cams.append(None)
            continue
        fk = centred_focal(im.camera, radial=True)
        if fk is None or fk[0] == 0:
            raise InputError(
                f"{where}: image {im.name!r} has camera {_describe(im.camera)}, which the "
                "bundler format (RADIAL f, w/2, h/2, k1, k2) cannot express: it needs "
                "fx == fy != 0, the principal point at the image centre and no tangential "
                "distortion"
            )
        _check_disk_size(where, im, im.camera, "bundler")
        cams.append(fk)
    lines = ["# Bundle file v0.3", f"{len(data.images)} 0"]
    listing = []
    for im, fk in zip(data.images, cams, strict=True):
        if fk is None or im.pose is None:
            listing.append(f"images/{im.name}")
            lines += ["0 0 0"] * 5
            continue
        listing.append(f"images/{im.name} 0 {_num(fk[0])}")
        R, t = BUNDLER_TO_COLMAP @ im.pose.R, BUNDLER_TO_COLMAP @ im.pose.t
        lines.append(" ".join(_sci(v) for v in fk))
        lines += [" ".join(_sci(v) for v in row) for row in R]
        lines.append(" ".join(_sci(v) for v in t))
    members: list[Member] = [(f"images/{im.name}", im.source) for im in data.images]
    members.append(("list.txt", "".join(f"{s}\n" for s in listing).encode()))
    members.append((f"{root.lower()}.out", "".join(f"{s}\n" for s in lines).encode()))
    return members, {im.name: im.name for im in data.images}


WRITERS = {
    "cambridge": _cambridge,
    "7scenes": _sevenscenes,
    "colmap": _colmap,
    "bundler": _bundler,
}


# --------------------------------------------------------------------------- zip
